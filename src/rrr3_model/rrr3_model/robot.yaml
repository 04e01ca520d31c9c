# The 3-RRR planar parallel manipulator of the paper (Sections II and VI). SI units.
# Angles in rad, lengths in m, masses in kg, inertias in kg m^2 about each body's centre of mass.
base_joints:            # O_i = (x_oi, y_oi), eq. 7
  - [0.0, 0.0]
  - [1.0, 0.0]
  - [0.5, 0.8660254037844386]   # sqrt(3)/2
l1: 0.5                 # proximal (actuated) link length
l2: 0.5                 # distal link length
l3: 0.2                 # platform joint to platform centre
platform_joint_angles:  # phi_i - phi, eq. 6: pi/6, 5 pi/6, -pi/2
  - 0.5235987755982988
  - 2.6179938779914944
  - -1.5707963267948966
proximal: {mass: 0.5, inertia: 0.05, com: 0.25}   # com: distance from the base joint O_i
distal: {mass: 0.3, inertia: 0.01, com: 0.25}     # com: distance from the elbow joint A_i
platform: {mass: 1.0, inertia: 0.1}               # centre of mass at the platform centre C
payload: {mass: 0.0, inertia: 0.0}                # extra load rigidly fixed at C ("loading conditions")
gravity: [0.0, 0.0]     # in-plane gravity vector (m/s^2); horizontal plane by default, see README
friction:               # joint friction torque -(viscous * w + coulomb * sign(w)), w = relative joint rate
  active_viscous: 0.0   # N m s/rad, actuated joints
  active_coulomb: 0.0   # N m
  passive_viscous: 0.0  # elbow and platform joints
  passive_coulomb: 0.0
  coulomb_smoothing: 0.001  # rad/s: sign(w) is replaced by tanh(w / coulomb_smoothing)
