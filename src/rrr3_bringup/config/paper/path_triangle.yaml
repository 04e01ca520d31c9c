# Triangle traced by the platform centre (phi = 0), the default equilateral one (side 0.25 m around
# the base centroid); the plant starts at rest on its first vertex.
plant_node:
  ros__parameters:
    initial_pose: [0.375, 0.21650635094610965, 0.0]
trajectory_node:
  ros__parameters:
    path: triangle
    vertices: [0.375, 0.21650635094610965, 0.625, 0.21650635094610965, 0.5, 0.4330127018922193]
    phi: 0.0
