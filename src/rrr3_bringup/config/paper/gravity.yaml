# The second set: the same matrix in a vertical plane, gravity along -y.
plant_node:
  ros__parameters:
    gravity: [0.0, -9.81]
