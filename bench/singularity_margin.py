"""Where a run stops at a parallel singularity, 1 ms RK4 step against a 10 us reference, per margin.

    python bench/singularity_margin.py

What integrate.MIN_MARGIN (0.005, the smallest `plant_node.singularity_margin`) rests on. The falls are the PID
runs of the paper's gravity set (`paper_matrix(True)`: triangle and rectangle, no / constant / harmonic
disturbance), every one of which falls into a parallel singularity within about 1.1 s. Each is run, for every
margin of MARGINS, twice through the project's own offline loop (`run_offline`, the scenario's backend): with
the plant's 1 ms physics step and with a 10 us one (`PlantConfig.physics_dt`, 100 RK4 substeps per period).

The comparison is closed loop: the same trajectory and control law, sampled and its command held over each
1 ms period in both runs; only the integration of the mechanism differs. That is the system plant_node
emulates, so the 10 us run is the truth the 1 ms one should reproduce (up to a stop of its own), and a
difference in where they stop is what a user of the plant would see. (Replaying the 1 ms run's torque sequence
into the fine integrator was the other choice; it feeds the reference torques computed from the coarse run's
states. Up to the stop the two closed-loop runs agree to 1e-7 rad (2e-6 at margin 0), so their commands agree to
that order too: the two comparisons differ only once one run has stopped, where replay has no torques left.)

Margins below MIN_MARGIN are refused by `integrate.check_margin`, which `Plant.__init__` calls; the compiled
physics step takes the margin as a plain number. To measure below it this script replaces the
`check_margin` name in `rrr3_sim.plant` by a [0, 1) check while it builds each plant (`_unchecked_margins`),
and puts it back afterwards: the library is not changed.

Printed per fall and margin: the sample k (t_k = k ms) whose control period's integration raised, for each
step, and why (`margin`: a measure below the margin; `FK`: forward kinematics did not converge, the only stop
left at margin 0; `-`: ran to the end of the trajectory); whether both stop in the same period; and max |dtheta|
(rad, over the joints) between the two runs at the last sample both have. For margin 0 also the largest
|dtheta| over all samples both have, how far the run that goes on travels past the sample where the other
stops (max |theta_k - theta_stop|), and whether either run changed assembly mode on the way (det A, which
changes sign between the two assembly modes that meet at a parallel singularity, leaves its starting sign).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from dataclasses import replace

import numpy as np
import rrr3_sim.plant as plant_module
from rrr3_bringup.matrix import paper_matrix
from rrr3_bringup.offline import ScenarioSetup, load_scenario, run_offline
from rrr3_bringup.run_data import RunData
from rrr3_model.integrate import MIN_MARGIN
from rrr3_model.jacobians import singularity_measures

STEP, REFERENCE = 1e-3, 1e-5  # s: the plant's physics step and the reference's
MARGINS = (0.0, 0.0005, 0.001, 0.0015, 0.002, 0.005, 0.02)


@contextlib.contextmanager
def _unchecked_margins() -> Iterator[None]:
    """`Plant` accepts any margin in [0, 1) while this lasts (the script's own bypass of MIN_MARGIN)."""
    checked = plant_module.check_margin

    def check(margin: float) -> None:
        if not 0.0 <= margin < 1.0:
            raise ValueError(f"margin must lie in [0, 1), got {margin!r}")

    plant_module.check_margin = check
    try:
        yield
    finally:
        plant_module.check_margin = checked


def run(setup: ScenarioSetup, dt: float, margin: float) -> RunData:
    """The scenario's closed loop with physics step `dt` and singularity margin `margin` (run_offline)."""
    config = replace(setup.plant.config, physics_dt=dt, singularity_margin=margin)
    with _unchecked_margins():
        return run_offline(replace(setup, plant=replace(setup.plant, config=config)))


def stop(r: RunData) -> tuple[str, str]:
    """(sample k whose period raised or '-', reason)."""
    if r.status == "completed":
        return "-", "-"
    reason = "margin" if "singularity reached" in r.message else ("FK" if "forward kinematics" in r.message
                                                                   else r.message[:30])
    return str(len(r) - 1), reason


def mode_changed(setup: ScenarioSetup, r: RunData) -> bool:
    det = singularity_measures(setup.plant.robot, r.pose, r.q_true).det_a
    return bool(np.any(np.sign(det) != np.sign(det[0])))


def margin_zero(setup: ScenarioSetup, coarse: RunData, fine: RunData) -> str:
    n = min(len(coarse), len(fine))
    common = float(np.abs(coarse.q_true[:n] - fine.q_true[:n]).max())
    text = f"max |dtheta| over the {n} common samples {common:.2g} rad"
    if len(coarse) != len(fine):
        on, longer, shorter = ("1 ms", coarse, fine) if len(coarse) > len(fine) else ("10 us", fine, coarse)
        travel = float(np.abs(longer.q_true[n:] - shorter.q_true[-1]).max())
        text += (f"; the {on} run goes on {len(longer) - n} periods past the other's stop, up to {travel:.2g} rad "
                 "from the state where the other stopped")
    changed = [name for name, r in (("1 ms", coarse), ("10 us", fine)) if mode_changed(setup, r)]
    text += "; assembly mode changed in: " + (", ".join(changed) if changed else "neither (det A keeps its sign)")
    return text


def main() -> None:
    setups = [load_scenario(sc) for sc in paper_matrix(True) if sc.name.split("-")[2] == "pid"]
    run_offline(setups[0], 5)  # JIT cache load
    t0 = time.perf_counter()
    print(f"Falls into a parallel singularity: {len(setups)} PID runs of the gravity set; 1 ms RK4 against a "
          f"{REFERENCE * 1e6:.0f} us reference, closed loop (command held per 1 ms period); MIN_MARGIN = {MIN_MARGIN}")
    print("k: the sample whose period's integration raised (t_k = k ms); |dtheta| at the last sample both have")
    agree = dict.fromkeys(MARGINS, True)
    worst = dict.fromkeys(MARGINS, 0.0)
    for setup in setups:
        print(f"\n{setup.scenario.name}")
        print(f"  {'margin':>7}  {'k 1 ms':>7} {'why':>6}  {'k 10 us':>7} {'why':>6}  {'same':>4}  "
              f"{'|dtheta| rad':>12}")
        for margin in MARGINS:
            coarse, fine = run(setup, STEP, margin), run(setup, REFERENCE, margin)
            (kc, why_c), (kf, why_f) = stop(coarse), stop(fine)
            n = min(len(coarse), len(fine))
            diff = float(np.abs(coarse.q_true[n - 1] - fine.q_true[n - 1]).max())
            same = kc == kf
            agree[margin] &= same
            worst[margin] = max(worst[margin], diff)
            print(f"  {margin:>7}  {kc:>7} {why_c:>6}  {kf:>7} {why_f:>6}  {'yes' if same else 'NO':>4}  {diff:>12.2g}")
            if margin == 0.0:
                print(f"           margin 0: {margin_zero(setup, coarse, fine)}")
    print("\nSummary over the falls (same: both steps stop in the same period in every fall):")
    for margin in MARGINS:
        print(f"  margin {margin:<7} same in all: {'yes' if agree[margin] else 'no ':<3}  "
              f"largest |dtheta| at the stop {worst[margin]:.2g} rad")
    ok = [m for m in MARGINS if all(agree[x] for x in MARGINS if x >= m)]
    if ok and min(ok) > 0.0:
        lowest = min(ok)
        print(f"Smallest margin tested from which every fall stops in the same period: {lowest}; "
              f"MIN_MARGIN = {MIN_MARGIN} is {MIN_MARGIN / lowest:.3g}x that")
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
