# (c) Disturbance rejection against frequency: the paper's 2 sin(omega t) N m on every joint, omega swept
# over four decades. The AFC estimate is one sample old, so its residual grows like A omega dt.
name: disturbance_frequency
scenarios: [triangle-harmonic-pid, triangle-harmonic-pid_afc]
axes:
  plant_node.disturbance.harmonic_omega: {logspace: [0.5, 3000.0, 27]}
chunk: 9
plots:
  - {kind: curve, x: plant_node.disturbance.harmonic_omega, y: orient_rms_mrad, log_x: true, log_y: true,
     file: disturbance_frequency.png, title: "orientation error against disturbance frequency (rad/s)"}
  - {kind: curve, x: plant_node.disturbance.harmonic_omega, y: pos_rms_mm, log_x: true, log_y: true,
     file: disturbance_frequency_pos.png, title: "position error against disturbance frequency (rad/s)"}
  - {kind: curve, x: plant_node.disturbance.harmonic_omega, y: afc_residual, log_x: true, log_y: true,
     delay_line: true, file: disturbance_frequency_rejection.png,
     title: "disturbance left after AFC, RMS(tau_d + Q*) / RMS(tau_d), against omega (PID: 1)"}
