# PID + Active Force Control (eq. 24 + eq. 27).
controller_node:
  ros__parameters:
    mode: pid_afc
