# (b) Sensor realism: white noise on the accelerometer (the AFC's own input), PID against PID+AFC,
# triangle under the constant 5 N m disturbance, three noise realisations per point.
name: sensor_noise
scenarios: [triangle-constant-pid, triangle-constant-pid_afc]
axes:
  plant_node.sensors.acceleration.noise_std: {logspace: [0.001, 100.0, 11]}
repeats: 3
chunk: 11
plots:
  - {kind: curve, x: plant_node.sensors.acceleration.noise_std, y: pos_rms_mm, log_x: true, log_y: true,
     file: sensor_noise.png, title: "tracking against accelerometer noise sigma (rad/s^2), band: 3 seeds"}
