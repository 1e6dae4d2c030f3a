"""The simulator: trajectories and motion classes, IMU models, the rendered camera and the
world texture."""
