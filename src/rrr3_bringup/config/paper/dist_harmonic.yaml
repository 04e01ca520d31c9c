# Harmonic disturbance 2 sin(5 t) N m on each actuated joint (paper Figs. 7-8).
plant_node:
  ros__parameters:
    disturbance.constant: [0.0, 0.0, 0.0]
    disturbance.harmonic_amplitude: [2.0, 2.0, 2.0]
    disturbance.harmonic_omega: 5.0
    disturbance.harmonic_phase: 0.0
