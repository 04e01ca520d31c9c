# PID alone (eq. 24).
controller_node:
  ros__parameters:
    mode: pid
