"""Plant emulation: integrator, disturbances, sensor models and the plant_node."""
