"""The pure core: everything that does not need ROS.

Domains, one sub-package each (the arrows a test holds):

* :mod:`.filter` — the quaternion UKF: its parameters, the numpy reference, the numba
  kernel, the streaming wrapper, sensor profiles, health and input checks.
* :mod:`.data` — recordings and what is measured from them: ESE650 data sets, IMU
  calibration and its fit, replay schedules, accuracy against ground truth.
* :mod:`.panorama` — camera model and equirectangular projection, the incremental
  panorama and its kernel, frame ↔ orientation pairing, image metrics.
* :mod:`.sim` — the simulator: trajectories and motion classes, IMU models, the rendered
  camera, the world texture (may use the other three).

Shared basics sit here: :mod:`.quaternion` (scalar first ``(w, x, y, z)``, body→world),
:mod:`.errors`, :mod:`.atomic`, :mod:`.outputs` (the output policy of every command and node),
:mod:`.yaml_numbers`, :mod:`.timestamps`.
Nothing in this package imports rclpy.
"""
