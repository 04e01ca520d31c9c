"""Who publishes on a loop topic: the ROS side of rrr3_ros.loop_protocol.PublisherGuard."""

from __future__ import annotations

import time

from rclpy.node import Node

from rrr3_ros.loop_protocol import PublisherGuard


def refresh_guard(node: Node, guard: PublisherGuard, count: int) -> bool:
    """Bring `guard` up to the topic's publisher `count` (the middleware's matched count, or
    count_publishers); the names are read from the graph only when the count changed, as that query costs
    milliseconds, and again now and then while a foreign publisher's node is not named yet. Logs the change
    (and the names once they are known); True when the foreign state changed."""
    if count == guard.count and not guard.unnamed:  # the common case, per message: nothing to read
        return False
    now = time.monotonic()
    if count == guard.count and not guard.names_pending(now):
        return False
    guard.names_read_at = now
    unnamed_before = guard.unnamed
    names = [f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in node.get_publishers_info_by_topic(guard.topic)]
    changed = guard.update(names, count)
    if changed and guard.foreign:
        node.get_logger().error(guard.describe())
    elif changed:
        node.get_logger().info(f"{guard.topic}: one publisher again, input accepted")
    elif unnamed_before and not guard.unnamed:
        node.get_logger().error(guard.describe())  # now with the names
    return changed
