"""The QoS profiles of every rrr3 topic, in one place.

Data topics (joint states, commands, setpoints, poses, diagnostics) and ``/clock`` are reliable
and volatile with a keep-last queue: reliable because a lost sample is a lost control tick or a
hole in the recording; volatile because a late joiner must not act on stale samples; the queue
absorbs bursts (lockstep runs at several kHz) while a slow reader catches up. rclpy's own
``/clock`` subscriber is best effort, which a reliable publisher serves as well.
"""

from __future__ import annotations

from collections.abc import Sequence

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

DATA_DEPTH = 100
CLOCK_DEPTH = 100


def data_qos(depth: int = DATA_DEPTH) -> QoSProfile:
    """Reliable, volatile, keep-last ``depth``: every data topic."""
    if depth < 1:
        raise ValueError(f"QoS depth must be >= 1, got {depth}")
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def clock_qos() -> QoSProfile:
    """``/clock`` publisher: reliable, so the recorder gets every tick of a lockstep run."""
    return data_qos(CLOCK_DEPTH)


def adapt_request_to_offers(offers: Sequence[QoSProfile], depth: int) -> QoSProfile:
    """Subscription QoS that connects to every publisher offer, as ``ros2 bag record`` picks it.

    Reliable only if every publisher is reliable, transient-local only if every one is; the
    rest stays at defaults, which match any offer. An empty offer list gives reliable/volatile.
    """
    every = bool(offers)
    reliable = every and all(o.reliability == ReliabilityPolicy.RELIABLE for o in offers)
    latched = every and all(o.durability == DurabilityPolicy.TRANSIENT_LOCAL for o in offers)
    qos = data_qos(depth)
    if every and not reliable:
        qos.reliability = ReliabilityPolicy.BEST_EFFORT
    if latched:
        qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    return qos
