"""The simulator: trajectories, motion classes and motion replayed from recorded tracks, IMU
models, the rendered camera and the world texture."""
