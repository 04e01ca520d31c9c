# Settings every paper scenario shares (paper Section VI). Layer scenario files after this one:
#   --params-file common.yaml --params-file path_triangle.yaml --params-file dist_constant.yaml --params-file ctrl_pid_afc.yaml
plant_node:
  ros__parameters:
    timing_mode: lockstep
    control_period: 0.001      # s: sensors sampled and commands applied at 1 kHz
    physics_dt: 0.001          # s: RK4 step (divides control_period)
    torque_limit: 100.0        # N m: far above what the paper's runs need
    gravity: [0.0, 0.0]        # horizontal plane; gravity.yaml makes it vertical
controller_node:
  ros__parameters:
    timing_mode: lockstep
    control_period: 0.001
    kp: [30.0, 30.0, 30.0]     # eq. 24, paper gains
    ki: [0.0, 0.0, 0.0]
    kd: [5.0, 5.0, 5.0]
    inertia_estimate: [0.05, 0.05, 0.05]   # IN, eq. 27
    torque_limit: 100.0
trajectory_node:
  ros__parameters:
    timing_mode: lockstep
    timing: constant_speed     # constant speed per edge, as the paper suggests
    speed: 0.1                 # m/s
    repetitions: 1
