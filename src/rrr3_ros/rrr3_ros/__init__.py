"""Shared ROS-shell helpers for rrr3 nodes: node runner with clean shutdown, QoS, message conversions."""
