"""Where the filter and the panorama meet: the camera in the loop, offline.

The filter (:mod:`ukf_orientation.core.filter`) takes rotations and knows nothing of
images; the panorama (:mod:`ukf_orientation.core.panorama`) registers frames and knows
nothing of the filter. :mod:`.visual_inertial` composes the two over a whole recording the
way the ``ukf`` and ``stitcher`` nodes do over DDS.
"""
from .visual_inertial import VisualInertialResult, estimate_with_camera

__all__ = ["VisualInertialResult", "estimate_with_camera"]
