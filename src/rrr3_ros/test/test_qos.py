"""qos.py: the project's profiles and the recorder's adaptation to publisher offers."""

from __future__ import annotations

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rrr3_ros.qos import DATA_DEPTH, adapt_request_to_offers, clock_qos, data_qos


def test_data_and_clock_profiles_are_reliable_volatile_keep_last():
    for qos in (data_qos(), clock_qos()):
        assert qos.reliability == ReliabilityPolicy.RELIABLE
        assert qos.durability == DurabilityPolicy.VOLATILE
        assert qos.history == HistoryPolicy.KEEP_LAST
    assert data_qos().depth == DATA_DEPTH
    assert data_qos(7).depth == 7


def test_depth_below_one_is_refused():
    with pytest.raises(ValueError, match="depth must be >= 1, got 0"):
        data_qos(0)


def _offer(reliability: ReliabilityPolicy, durability: DurabilityPolicy) -> QoSProfile:
    return QoSProfile(depth=5, reliability=reliability, durability=durability)


R, B = ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT
V, T = DurabilityPolicy.VOLATILE, DurabilityPolicy.TRANSIENT_LOCAL


@pytest.mark.parametrize(
    ("offers", "reliability", "durability"),
    [
        ([], R, V),
        ([_offer(R, V)], R, V),
        ([_offer(R, T), _offer(R, T)], R, T),
        ([_offer(R, T), _offer(B, V)], B, V),
        ([_offer(B, T)], B, T),
    ],
)
def test_request_matches_every_offer(offers, reliability, durability):
    qos = adapt_request_to_offers(offers, depth=321)
    assert (qos.reliability, qos.durability, qos.depth) == (reliability, durability, 321)
