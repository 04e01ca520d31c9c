"""Triangle and rectangle platform paths, timing laws, joint setpoints and the trajectory_node."""
