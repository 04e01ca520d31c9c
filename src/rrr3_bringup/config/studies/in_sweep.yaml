# (a) How far can IN be from the truth? PID+AFC on both paths, IN swept up to past the full-robot bound
# 2 lambda_min(M - Kd dt/4) (rrr3_bringup.stability), drawn on the plots and along each path.
name: in_sweep
scenarios: [triangle-none-pid_afc, rectangle-none-pid_afc]
axes:
  controller_node.inertia_estimate: {linspace: [0.01, 0.34, 34]}
chunk: 8
plots:
  - {kind: curve, x: controller_node.inertia_estimate, y: pos_rms_mm, log_y: true, bound: true, file: in_sweep_tracking.png,
     title: "PID+AFC tracking against IN (x: diverged)"}
  - {kind: boundary, x: controller_node.inertia_estimate, bound: true, file: in_sweep_boundary.png,
     title: "stable fraction against IN, with each path's bound"}
  - {kind: bound_along_path, file: in_sweep_bound_along_path.png, title: "full-robot AFC bound along each path"}
