"""3-RRR planar parallel manipulator model: parameters, kinematics, NOC dynamics (no ROS imports)."""
