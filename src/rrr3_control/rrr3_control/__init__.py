"""PID and PID+AFC joint controllers and the controller_node."""
