"""One rigid joint (pure inertia) under a constant disturbance: PID vs PID+AFC.

Plant: I qdd = tau + d with the command held over each period (ZOH) and the double integrator
integrated exactly. Sensors at sample k: q_k, qd_k exactly; the force sensor reads the torque
applied over the last period, tau_{k-1}; the accelerometer reads (tau_{k-1} + d) / I. This is
the one-sample-delay loop of the README, whose stability conditions these tests check.
"""

import math

import numpy as np
import pytest
from rrr3_control.controller import (
    ControllerConfig,
    JointController,
    JointMeasurement,
    JointSetpoint,
    Mode,
)
from rrr3_control.pid import PIDGains

INERTIA = 0.1  # I, kg m^2
DISTURBANCE = 5.0  # d, Nm
DT = 1e-3
KP, KD = 30.0, 5.0  # the paper's gains (Ki = 0)
STEPS = 3000
BLOW_UP = 1e6  # |tau| (Nm) taken as divergence


def simulate(inertia_estimate, mode=Mode.PID_AFC, filter_tau=0.0, steps=STEPS):
    """Run the loop from rest at q = q* = 0; return the arrays of q_k and tau_k (stops early
    once |tau| exceeds BLOW_UP)."""
    config = ControllerConfig(
        gains=PIDGains(kp=KP, ki=0.0, kd=KD),
        inertia_estimate=inertia_estimate,
        afc_filter_tau=filter_tau,
        torque_limit=None,
        mode=mode,
        dt=DT,
    )
    controller = JointController(config, n=1)
    zero = np.zeros(1)
    setpoint = JointSetpoint(q=zero, qd=zero, qdd=zero)
    q, qd, tau_prev = 0.0, 0.0, 0.0
    qs, taus = [], []
    for _ in range(steps):
        sensed = JointMeasurement(
            *(np.array([v]) for v in (q, qd, tau_prev, (tau_prev + DISTURBANCE) / INERTIA))
        )
        tau = float(controller.step(setpoint, sensed).tau_cmd[0])
        acc = (tau + DISTURBANCE) / INERTIA
        q, qd = q + DT * qd + 0.5 * DT * DT * acc, qd + DT * acc
        tau_prev = tau
        qs.append(q)
        taus.append(tau)
        if abs(tau) > BLOW_UP:
            break
    return np.array(qs), np.array(taus)


def inner_pole(inertia_estimate, filter_tau=0.0):
    """README: the AFC loop alone, tau_k = u_k + [a + (1 - a)(1 - IN/I)] tau_{k-1} + ..."""
    a = math.exp(-DT / filter_tau) if filter_tau > 0 else 0.0
    return a + (1.0 - a) * (1.0 - inertia_estimate / INERTIA)


def closed_loop_roots(inertia_estimate, filter_tau=0.0):
    """README: roots of (z - a - (1 - a) p)(z - 1)^2 + (z - a)[Kp dt^2 (z + 1)/(2I)
    + Kd dt (z - 1)/I], p = 1 - IN/I: the whole loop, PID included."""
    a = math.exp(-DT / filter_tau) if filter_tau > 0 else 0.0
    p = 1.0 - inertia_estimate / INERTIA
    z_minus_1 = np.poly1d([1.0, -1.0])
    poly = np.poly1d([1.0, -(a + (1.0 - a) * p)]) * z_minus_1 * z_minus_1 + np.poly1d(
        [1.0, -a]
    ) * (np.poly1d([1.0, 1.0]) * KP * DT**2 / (2 * INERTIA) + z_minus_1 * KD * DT / INERTIA)
    return poly.r


def spectral_radius(inertia_estimate, filter_tau=0.0):
    return float(np.max(np.abs(closed_loop_roots(inertia_estimate, filter_tau))))


@pytest.mark.parametrize("inertia_estimate", [0.05, 0.1, 0.19])
def test_afc_removes_the_offset_when_the_condition_holds(inertia_estimate):
    assert abs(inner_pole(inertia_estimate)) < 1.0  # 0 < IN < 2I
    assert spectral_radius(inertia_estimate) < 1.0
    qs, taus = simulate(inertia_estimate)
    assert len(qs) == STEPS
    assert abs(qs[-1]) < 1e-9 * DISTURBANCE / KP
    # the command settles on -d: the estimate cancels the disturbance the PID never sees
    assert taus[-1] == pytest.approx(-DISTURBANCE, abs=1e-9)


def test_pid_alone_keeps_the_offset_d_over_kp():
    qs, taus = simulate(0.05, mode=Mode.PID)
    assert qs[-1] == pytest.approx(DISTURBANCE / KP, rel=1e-6)  # e = q* - q = -d/Kp
    assert taus[-1] == pytest.approx(-DISTURBANCE, rel=1e-6)


@pytest.mark.parametrize("inertia_estimate", [0.21, 0.3])
def test_afc_diverges_beyond_twice_the_inertia(inertia_estimate):
    assert abs(inner_pole(inertia_estimate)) > 1.0  # IN > 2I
    _, taus = simulate(inertia_estimate)
    assert abs(taus[-1]) > BLOW_UP and len(taus) < STEPS
    growth = abs(taus[-1] / taus[-2])
    # the measured growth per sample is the dominant closed-loop root, which the inner pole
    # 1 - IN/I approximates (the D term adds Kd dt / (2I) to its magnitude)
    assert growth == pytest.approx(spectral_radius(inertia_estimate), rel=1e-3)
    assert growth == pytest.approx(abs(inner_pole(inertia_estimate)), rel=0.05)
    assert np.sign(taus[-1]) != np.sign(taus[-2])  # the pole is negative: Nyquist ringing


def test_derivative_term_shifts_the_upper_bound_to_2i_minus_kd_dt_over_2():
    bound = 2 * INERTIA - KD * DT / 2
    assert np.min(np.abs(closed_loop_roots(bound) + 1.0)) < 1e-9  # a root exactly at z = -1
    assert spectral_radius(bound - 1e-4) < 1.0 < spectral_radius(bound + 1e-4)
    # 0.199 satisfies 0 < IN < 2I, yet the whole loop diverges, as the refined bound says
    _, taus = simulate(0.199)
    assert abs(taus[-1]) > BLOW_UP
    assert abs(taus[-1] / taus[-2]) == pytest.approx(spectral_radius(0.199), rel=1e-3)


def test_tiny_inertia_estimate_destabilises_the_outer_loop():
    # README: with the paper gains the whole loop also needs IN above about 6e-4 kg m^2
    assert spectral_radius(1e-4) > 1.0 > spectral_radius(1e-3)
    qs, _ = simulate(1e-4)
    assert np.max(np.abs(qs[-300:])) > 100 * np.max(np.abs(qs[:300]))
    qs, _ = simulate(1e-3)
    assert np.max(np.abs(qs[-300:])) < 0.01 * np.max(np.abs(qs[:300]))


def test_the_filter_widens_the_stable_range():
    tau_f = DT  # a = exp(-1)
    a = math.exp(-1.0)
    bound = (2 * INERTIA - (1 + a) * KD * DT / 2) / (1 - a)  # README, filtered
    assert 2 * INERTIA < 0.3 < bound < 0.34
    assert np.min(np.abs(closed_loop_roots(bound, tau_f) + 1.0)) < 1e-9
    assert abs(inner_pole(0.3, tau_f)) < 1.0 < abs(inner_pole(0.34, tau_f))
    qs, taus = simulate(0.3, filter_tau=tau_f)
    assert len(qs) == STEPS and abs(qs[-1]) < 1e-9 * DISTURBANCE / KP
    assert taus[-1] == pytest.approx(-DISTURBANCE, abs=1e-9)
    _, taus = simulate(0.34, filter_tau=tau_f)
    assert abs(taus[-1]) > BLOW_UP
    assert abs(taus[-1] / taus[-2]) == pytest.approx(spectral_radius(0.34, tau_f), rel=1e-3)
