"""One closed-loop run as arrays: what the offline runner logs and what analysis reads back from MCAP.

Row k is control sample k at time t[k]: the sensor sample, the setpoint used with it, the command
computed from them, the torque the plant actually applied over [t_k, t_k+1) (the command, saturated,
or the one held when no fresh command came in time), the true joint state, the true disturbance and
the AFC estimate.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np

# RunData.audit's reasons: messages refused as the loop would refuse them; values lacking (no message for a
# sample, not recorded, topic absent); and what is only noted (a setpoint held from the sample before, a
# resend collapsed, a message beyond the analysed window or for a sample the plant did not record).
REJECTED = ("wrong_names", "wrong_size", "non_finite", "no_point", "off_grid", "before_start", "conflicting",
            "conflicting_unresolved")
LACKING = ("missing", "not_recorded", "absent")
NOTED = ("held", "resent", "outside_window", "unmatched")

RUN_FIELDS = (
    "t", "q_des", "qd_des", "q", "qd", "effort", "acceleration", "pose_des", "pose",
    "tau_cmd", "disturbance", "q_star", "q_true", "qd_true", "tau_applied",
)


@dataclass(frozen=True)
class RunData:
    name: str
    t: np.ndarray  # (n,) s
    q_des: np.ndarray  # (n, 3) joint setpoints, rad
    qd_des: np.ndarray
    q: np.ndarray  # (n, 3) sensed joint angles
    qd: np.ndarray
    effort: np.ndarray  # sensed actuator torque
    acceleration: np.ndarray  # sensed joint acceleration
    pose_des: np.ndarray  # (n, 3) desired platform pose
    pose: np.ndarray  # (n, 3) true platform pose
    tau_cmd: np.ndarray  # (n, 3) command computed at t_k
    disturbance: np.ndarray  # (n, 3) true injected disturbance at t_k
    q_star: np.ndarray  # (n, 3) AFC estimate (zeros under PID)
    q_true: np.ndarray  # (n, 3) true joint angles at t_k (the sensors' input)
    qd_true: np.ndarray  # (n, 3) true joint velocities at t_k
    tau_applied: np.ndarray  # (n, 3) actuator torque the plant applied over [t_k, t_k+1) (saturated)
    status: str = "completed"  # or "singular" / "failed"
    message: str = ""
    meta: dict[str, str] = field(default_factory=dict)
    # A recorded run's messages per topic that analysis set aside or found missing, by reason
    # (rrr3_bringup.analysis.REJECTED / NOTED); empty for offline runs.
    audit: dict[str, dict[str, int]] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def head(self, n: int) -> RunData:
        """The first `n` samples."""
        return replace(self, **{k: v[:n] for k, v in self.arrays().items()})

    def arrays(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name in RUN_FIELDS}

    def audit_summary(self, reasons: tuple[str, ...] = REJECTED + LACKING) -> str:
        """Counts of `reasons` per topic on one line ('' if none): by default what was refused or lacks."""
        parts = []
        for topic, counts in sorted(self.audit.items()):
            items = [f"{k} {counts[k]}" for k in reasons if counts.get(k)]
            if items:
                parts.append(f"{topic}: {', '.join(items)}")
        return "; ".join(parts)
