# Estimated IN (beyond the paper, its stated future work): the paper's constant IN = 0.05 against IN from the
# model's M(q) (diagonal, full) and a model-free recursive least squares, under accelerometer noise.
name: inertia_laws
scenarios: [rectangle-harmonic-pid_afc, triangle-constant-pid_afc]
inertia: [constant, model_diagonal, model_full, rls]
axes:
  plant_node.sensors.acceleration.noise_std: [0.0, 0.3, 3.0, 30.0]
repeats: 2
duration: 4.0
chunk: 4
plots:
  - {kind: curve, x: plant_node.sensors.acceleration.noise_std, y: pos_rms_mm, by: scenario+inertia, log_y: true,
     file: inertia_laws.png, title: "IN laws: tracking against accelerometer noise (rad/s^2)"}
  - {kind: inertia_convergence, scenario: rectangle-harmonic-pid_afc, law: rls, file: inertia_rls_convergence.png,
     title: "model-free RLS estimate of IN (diagonal) against the robot's M_ii(q(t))"}
