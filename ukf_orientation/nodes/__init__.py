"""Thin ROS 2 nodes over the core: parameters, QoS, callbacks and logging only.

One node per module, each with a ``main(args=None)`` console-script entry point.
"""
