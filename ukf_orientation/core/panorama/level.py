"""The panorama shown level: the canvas turned into the gravity-aligned world.

The stitcher composes frames in its panorama's own frame, which the first frames fixed
(their orientation came from the IMU, with the filter's tilt error of that moment). The
filter learns that frame's rotation into the gravity-aligned world, ``R_wp``
(panorama→world, :mod:`ukf_orientation.core.filter.camera`); :class:`LevelView` gives the
canvas turned by it, so that "up" in the image is up. The remap tables are made when an
image is asked for (not for every rotation received) and kept while the rotation moves
by less than :data:`TOLERANCE_RAD` (a tenth of a canvas pixel at 1920 columns), so a
steady rotation costs one ``cv2.remap`` per output. Quaternions scalar first.
"""
from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from .. import quaternion as quat
from .projection import direction_to_pixel, pixel_to_direction

__all__ = ["LevelView", "TOLERANCE_RAD"]

#: Largest change of the rotation (rad) for which the remap tables are reused.
TOLERANCE_RAD = 3e-4


class LevelView:
    """The canvas of ``width × height`` turned by a panorama→world rotation."""

    def __init__(self, width: int, height: int) -> None:
        self.width, self.height = int(width), int(height)
        #: the rotation set last, and the one the remap tables were made for
        self.q: NDArray[np.float64] | None = None
        self._q_maps: NDArray[np.float64] | None = None
        self._maps: tuple[NDArray, NDArray] | None = None
        self._directions: NDArray[np.float32] | None = None

    def set_rotation(self, q_wp) -> None:
        """The panorama→world rotation (scalar first) to show the canvas in."""
        self.q = quat.normalize(np.asarray(q_wp, dtype=np.float64))

    def _update_maps(self) -> None:
        q = self.q
        if (self._q_maps is not None
                and float(quat.angle_between(q, self._q_maps)) < TOLERANCE_RAD):
            return
        h, w = self.height, self.width
        if self._directions is None:
            vv, uu = np.mgrid[0:h, 0:w]
            self._directions = pixel_to_direction(uu, vv, w, h).astype(np.float32)
        # Output pixel with world direction d shows the canvas at R_wpᵀ d.
        d = self._directions @ quat.to_matrix(q).astype(np.float32)
        u, v = direction_to_pixel(d, w, h)
        self._maps = (np.ascontiguousarray(u, dtype=np.float32),
                      np.ascontiguousarray(np.clip(v, 0, h - 1), dtype=np.float32))
        self._q_maps = q

    def image(self, canvas: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """``canvas`` turned into the world (as it is before any rotation was set)."""
        if self.q is None:
            return canvas
        self._update_maps()
        return cv2.remap(np.ascontiguousarray(canvas), self._maps[0], self._maps[1],
                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
