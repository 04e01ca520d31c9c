# (b) Sensor realism: a constant accelerometer bias (rad/s^2): AFC turns it into a torque error IN * bias.
name: sensor_bias
scenarios: [triangle-constant-pid, triangle-constant-pid_afc]
axes:
  plant_node.sensors.acceleration.bias: {linspace: [-20.0, 20.0, 9]}
chunk: 9
plots:
  - {kind: curve, x: plant_node.sensors.acceleration.bias, y: pos_rms_mm, log_y: true, file: sensor_bias.png,
     title: "tracking against accelerometer bias (rad/s^2)"}
