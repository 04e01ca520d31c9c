# Constant 5 N m disturbance torque on each actuated joint (paper Figs. 5-6).
plant_node:
  ros__parameters:
    disturbance.constant: [5.0, 5.0, 5.0]
    disturbance.harmonic_amplitude: [0.0, 0.0, 0.0]
