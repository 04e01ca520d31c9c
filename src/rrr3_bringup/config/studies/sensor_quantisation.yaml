# (b) Sensor realism: encoder quantisation (resolution of the joint angle), PID against PID+AFC.
name: sensor_quantisation
scenarios: [triangle-constant-pid, triangle-constant-pid_afc]
axes:
  plant_node.sensors.position.resolution: {logspace: [1.0e-6, 1.0e-2, 9]}
chunk: 9
plots:
  - {kind: curve, x: plant_node.sensors.position.resolution, y: pos_rms_mm, log_x: true, log_y: true,
     file: sensor_quantisation.png, title: "tracking against encoder resolution (rad)"}
