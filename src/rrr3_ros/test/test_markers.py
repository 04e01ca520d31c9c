"""The mechanism markers: the lines a viewer draws are the robot's joints."""

from __future__ import annotations

import numpy as np
from rrr3_model.kinematics import elbows, inverse_kinematics, platform_joints
from rrr3_model.params import paper_robot
from rrr3_ros.messages import mechanism_markers
from visualization_msgs.msg import Marker


def test_markers_draw_legs_and_platform():
    robot = paper_robot()
    pose = np.array([0.5, 0.3, 0.1])
    theta = inverse_kinematics(robot, pose)
    a, b = elbows(robot, theta), platform_joints(robot, pose)
    msg = mechanism_markers(1_500_000_000, robot.base_joints, a, b)
    legs, plate = msg.markers
    assert legs.type == Marker.LINE_LIST and plate.type == Marker.LINE_STRIP
    pts = np.array([[p.x, p.y] for p in legs.points]).reshape(3, 4, 2)
    np.testing.assert_allclose(pts[:, 0], robot.base_joints)
    np.testing.assert_allclose(pts[:, 1], a)
    np.testing.assert_allclose(pts[:, 3], b)
    # Every drawn distal link has the length l2: the drawing is an assembled mechanism.
    np.testing.assert_allclose(np.linalg.norm(pts[:, 3] - pts[:, 2], axis=1), robot.l2, rtol=1e-12)
    ring = np.array([[p.x, p.y] for p in plate.points])
    np.testing.assert_allclose(ring[0], ring[-1])
    assert legs.header.stamp.sec == 1 and legs.header.stamp.nanosec == 500_000_000
