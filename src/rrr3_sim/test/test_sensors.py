import math

import numpy as np
from rrr3_sim.sensors import CHANNELS, SensorChannel, SensorSpec, SensorSuite

DT = 1e-3
ZERO3 = np.zeros(3)


def test_ideal_channel_is_bit_for_bit_identity():
    rng = np.random.default_rng(7)
    channel = SensorChannel(SensorSpec(), DT)
    for _ in range(50):
        x = rng.normal(size=3) * 10.0 ** rng.integers(-300, 300, size=3)
        assert channel.sample(x).tobytes() == x.tobytes()
    x = np.array([-0.0, 5e-324, -1.0000000000000002])
    assert channel.sample(x).tobytes() == x.tobytes()


def test_ideal_suite_is_identity():
    suite = SensorSuite({}, DT, seed=1)
    true = {name: np.array([0.1, -0.2, 1e-17]) * (i + 1) for i, name in enumerate(CHANNELS)}
    out = suite.sample(true)
    for name in CHANNELS:
        assert out[name].tobytes() == true[name].tobytes()


def test_bias():
    out = SensorChannel(SensorSpec(bias=0.25), DT).sample([1.0, -1.0, 0.0])
    np.testing.assert_array_equal(out, [1.25, -0.75, 0.25])


def test_quantisation_rounds_to_the_nearest_step():
    channel = SensorChannel(SensorSpec(resolution=0.01), DT)
    np.testing.assert_allclose(channel.sample([0.123, 0.127, -0.004]), [0.12, 0.13, 0.0])
    x = np.random.default_rng(3).uniform(-1, 1, size=3)
    out = channel.sample(x)
    assert np.all(np.abs(out - x) <= 0.005 + 1e-15)
    np.testing.assert_allclose(out / 0.01, np.round(out / 0.01), atol=1e-9)


def test_bias_is_added_before_quantisation():
    out = SensorChannel(SensorSpec(bias=0.004, resolution=0.01), DT).sample([0.003, 0, 0])
    np.testing.assert_allclose(out, [0.01, 0.0, 0.0])  # quantise-then-bias would give 0.004


def test_lag_step_response():
    tau = 5e-3
    a = math.exp(-DT / tau)
    channel = SensorChannel(SensorSpec(lag_tau=tau), DT)
    channel.reset(np.zeros(3))
    for k in range(1, 12):
        np.testing.assert_allclose(channel.sample(np.ones(3)), 1.0 - a**k)
    channel.reset(np.zeros(3))
    for _ in range(5):  # one time constant
        y = channel.sample(np.full(3, 2.0))
    np.testing.assert_allclose(y, 2.0 * (1.0 - math.exp(-1.0)))


def test_delay_in_samples():
    channel = SensorChannel(SensorSpec(delay_samples=2), DT, n=1)
    channel.reset([9.0])
    assert [channel.sample([float(k)])[0] for k in range(5)] == [9.0, 9.0, 0.0, 1.0, 2.0]
    channel.reset()  # no initial value: the history starts at the first sample
    assert [channel.sample([float(k)])[0] for k in range(4)] == [0.0, 0.0, 0.0, 1.0]


def test_lag_comes_before_delay():
    tau = 2e-3
    a = math.exp(-DT / tau)
    channel = SensorChannel(SensorSpec(lag_tau=tau, delay_samples=1), DT, n=1)
    channel.reset([0.0])
    out = [channel.sample([1.0])[0] for _ in range(4)]
    np.testing.assert_allclose(out, [0.0, 1 - a, 1 - a**2, 1 - a**3])


def test_reading_does_not_alias_the_lag_state():
    channel, twin = (SensorChannel(SensorSpec(lag_tau=1e-2), DT, n=1) for _ in range(2))
    for c in (channel, twin):
        c.reset([0.0])
    channel.sample([1.0])[0] = 1e9  # a caller scribbling on its reading...
    twin.sample([1.0])
    # ...must not change what the lag remembers
    np.testing.assert_array_equal(channel.sample([1.0]), twin.sample([1.0]))


def test_noise_statistics_with_a_seed():
    std, bias, count = 0.1, 0.02, 20000
    suite = SensorSuite({"effort": SensorSpec(noise_std=std, bias=bias)}, DT, seed=42)
    zeros = {name: np.zeros(3) for name in CHANNELS}
    samples = np.array([suite.sample(zeros)["effort"] for _ in range(count)])
    assert np.all(np.abs(samples.mean(axis=0) - bias) < 5 * std / math.sqrt(count))
    np.testing.assert_allclose(samples.std(axis=0), std, rtol=0.03)
    # joints draw independent values
    assert abs(np.corrcoef(samples[:, 0], samples[:, 1])[0, 1]) < 0.05


def test_same_seed_same_samples_and_independent_streams():
    def run(specs, seed):
        suite = SensorSuite(specs, DT, seed=seed)
        true = {name: np.zeros(3) for name in CHANNELS}
        return [suite.sample(true) for _ in range(20)]

    noisy = SensorSpec(noise_std=0.5)
    a = run({"position": noisy, "acceleration": noisy}, seed=5)
    b = run({"position": noisy, "acceleration": noisy}, seed=5)
    for x, y in zip(a, b, strict=True):
        for name in CHANNELS:
            np.testing.assert_array_equal(x[name], y[name])
    c = run({"position": noisy, "acceleration": noisy}, seed=6)
    assert not np.array_equal(a[0]["position"], c[0]["position"])
    assert not np.array_equal(a[0]["position"], a[0]["acceleration"])
    # a channel's stream does not depend on the other channels being noisy
    d = run({"position": noisy}, seed=5)
    for x, y in zip(a, d, strict=True):
        np.testing.assert_array_equal(x["position"], y["position"])


def test_suite_reset_sets_initial_values_per_channel():
    suite = SensorSuite({"velocity": SensorSpec(delay_samples=1)}, DT, seed=0)
    suite.reset({"velocity": [7.0, 7.0, 7.0]})
    true = {name: np.ones(3) for name in CHANNELS}
    np.testing.assert_array_equal(suite.sample(true)["velocity"], [7.0, 7.0, 7.0])
    np.testing.assert_array_equal(suite.sample(true)["velocity"], [1.0, 1.0, 1.0])
    assert suite.specs["velocity"].delay_samples == 1 and suite.specs["position"].ideal


def test_reading_is_a_fresh_array_even_when_ideal():
    x = np.array([0.1, 0.2, 0.3])
    out = SensorChannel(SensorSpec(), DT).sample(x)
    out[0] = 9.0
    assert x[0] == 0.1
