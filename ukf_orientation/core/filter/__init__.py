"""The quaternion UKF (Kraft 2003): parameters, reference, compiled kernel, streaming
wrapper, sensor profiles, health and input checks."""
