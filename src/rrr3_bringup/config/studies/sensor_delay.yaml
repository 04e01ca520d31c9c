# (b) Sensor realism: every sensor delayed by the same number of samples (on top of the loop's own one).
name: sensor_delay
scenarios: [triangle-constant-pid, triangle-constant-pid_afc]
axes:
  plant_node.sensors.delay_samples: [0, 1, 2, 3, 4, 6, 8, 12]
chunk: 8
plots:
  - {kind: curve, x: plant_node.sensors.delay_samples, y: pos_rms_mm, log_y: true, file: sensor_delay.png,
     title: "tracking against sensor delay (samples of 1 ms; x: diverged or singular)"}
