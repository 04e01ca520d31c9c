# Rectangle traced by the platform centre (phi = 0), 0.25 m x 0.15 m around the base centroid;
# the plant starts at rest on its first corner.
plant_node:
  ros__parameters:
    initial_pose: [0.375, 0.21367513459481287, 0.0]
trajectory_node:
  ros__parameters:
    path: rectangle
    vertices: [0.375, 0.21367513459481287, 0.625, 0.21367513459481287, 0.625, 0.36367513459481287, 0.375, 0.36367513459481287]
    phi: 0.0
