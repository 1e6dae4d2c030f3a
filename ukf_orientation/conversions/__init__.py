"""Message ↔ numpy conversions: the only layer that knows both ROS messages and the core.

* :mod:`.stamp`: ``builtin_interfaces/Time`` ↔ float seconds / integer nanoseconds (exact),
  ``rosgraph_msgs/Clock``;
* :mod:`.imu`: ``sensor_msgs/Imu``, ``geometry_msgs/Quaternion[Stamped]`` (ROS order
  ``x, y, z, w``; the core is scalar-first ``w, x, y, z``).

Nothing here creates a node or a context; every function is pure and cheap.
"""
