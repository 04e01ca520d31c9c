"""Realtime mode on the real node processes: wall-clock timers at 1 kHz close the loop for ~2 s and
the controller reports its loop timing, as a hardware loop would."""

from __future__ import annotations

import statistics

from diagnostic_msgs.msg import DiagnosticArray
from rrr3_bringup.matrix import scenario

PERIOD = 0.001  # s, the paper scenarios' control period
RUN_S = 2.0  # s; the plant counts its own ticks, so this is also about 2 s of wall time
TIMING_KEYS = ("ticks", "period_mean_s", "period_p50_s", "period_p99_s", "period_max_s", "missed_deadlines",
               "compute_mean_s", "compute_max_s", "latency_p50_s", "latency_p99_s", "latency_max_s")


def test_realtime_loop_reports_its_timing(nodes, probe) -> None:
    """timing_mode realtime on all three nodes (use_sim_time false): the loop closes at 1 kHz for
    ~2 s; the controller's /diagnostics and its stats_file report achieved period, latency and
    missed deadlines, and the median period is near 1 ms."""
    windows: list[dict[str, str]] = []

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name.startswith("controller_node: "):
                windows.append({kv.key: kv.value for kv in st.values})

    probe.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 100)
    files = scenario("triangle", "constant", "pid_afc").param_files
    rt = {"timing_mode": "realtime", "use_sim_time": False}
    ctrl = nodes.start("controller_node", files, rt, ready=False)
    traj = nodes.start("trajectory_node", files, rt, ready=False)
    for proc in (ctrl, traj):
        proc.wait_for_log("ready: spinning", timeout=60.0)
    plant = nodes.start("plant_node", files, {**rt, "duration": RUN_S})
    assert plant.wait(timeout=RUN_S + 30.0) == 0, plant.log_tail()
    assert ctrl.stop() == 0 and traj.stop() == 0
    plant_stats, ctrl_stats = nodes.stats("plant_node"), nodes.stats("controller_node")
    assert plant_stats["state"] == "DONE"
    loop = ctrl_stats["loop"]
    for key in (*TIMING_KEYS, "skipped_ticks"):
        assert key in loop, key
    print(f"realtime loop: {loop}; plant commands {plant_stats['commands']}")
    # Within 10 % on a quiet machine (bench/bench_lockstep.py measures it over 60 s); this suite
    # shares 2 cores with other processes, so the test allows 50 %.
    assert abs(loop["period_p50_s"] - PERIOD) <= 0.5 * PERIOD, loop
    # The loop closed: commands went out on most timer ticks (the two unsynchronised 1 kHz timers beat,
    # so some ticks find no new sample; those are counted, not hidden).
    assert loop["ticks"] + loop["skipped_ticks"] >= 0.75 * RUN_S / PERIOD, loop
    assert loop["ticks"] >= 0.5 * plant_stats["published"]["joint_states"], (loop, plant_stats)
    assert 0 <= loop["missed_deadlines"] < loop["ticks"] + loop["skipped_ticks"]
    # The plant applied fresh commands through the run (measured: 40-60 % of its 1 kHz ticks carry a
    # new one; the others hold the last, as the unsynchronised timers and newest-only queues imply).
    assert plant_stats["commands"] >= 0.25 * RUN_S / PERIOD, plant_stats
    # Diagnostics at 10 Hz carry the same fields per window; the busy windows run at 1 kHz too.
    with probe.lock:
        busy = [w for w in windows if int(w.get("ticks", "0")) >= 20]  # commands in a 0.1 s window
    assert len(busy) >= 10, windows
    assert all(k in w for w in busy for k in (*TIMING_KEYS, "rejected"))
    p50 = statistics.median(float(w["period_p50_s"]) for w in busy)
    assert abs(p50 - PERIOD) <= 0.5 * PERIOD, p50  # same allowance as above, for a shared machine
