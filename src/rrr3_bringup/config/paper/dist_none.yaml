# No disturbance torque.
plant_node:
  ros__parameters:
    disturbance.constant: [0.0, 0.0, 0.0]
    disturbance.harmonic_amplitude: [0.0, 0.0, 0.0]
