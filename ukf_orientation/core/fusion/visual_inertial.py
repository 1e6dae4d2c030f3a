"""The filter with the camera in the loop over a whole recording, as the nodes run it.

For each IMU sample the filter (:class:`~ukf_orientation.core.filter.delayed.
DelayedFilter`) is updated and its orientation kept; each camera frame stamped up to that
sample is then paired with the orientation at its stamp (slerp between the estimates
before and after it, as the stitcher's frame pairing does), registered to the panorama
composed so far (:class:`~ukf_orientation.core.panorama.registration.
IncrementalRegistration`), added to it, and — when the registration refined it — given
to the filter as a rotation at the frame's stamp, a sample late, as it reaches the
``ukf`` node. So the published stream is causal and equals the nodes' where the
registration arrives one sample after its frame.

Orientations body→world, scalar-first; stamps in seconds; accelerometer m/s², gyro rad/s.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .. import quaternion as quat
from ..filter.delayed import DelayedFilter
from ..filter.params import FilterParams
from ..filter.ukf import OrientationUKF
from ..panorama.projection import Panorama, PinholeCamera
from ..panorama.registration import IncrementalRegistration, Status, rotation_variance

__all__ = ["VisualInertialResult", "estimate_with_camera"]


@dataclass
class VisualInertialResult:
    """The fused orientations ``q`` ``(N, 4)`` (one per IMU sample), the orientation each
    frame was stitched at ``camera_q`` ``(F, 4)`` (the camera alone; NaN for a frame not
    stitched), the panorama, the filter's camera counters and the registration's, the
    panorama frame's rotation into the world and the filter itself (its ``fusion``: what
    it learnt of the panorama's frame, the mounting and the camera clock)."""

    q: NDArray[np.float64]
    camera_q: NDArray[np.float64]
    panorama: Panorama
    counters: dict = field(default_factory=dict)
    registration: dict = field(default_factory=dict)
    filter_counters: object = None
    map_rotation: NDArray[np.float64] | None = None
    filter: DelayedFilter | None = None
    cov: NDArray[np.float64] | None = None


def estimate_with_camera(ts: NDArray, accel: NDArray, gyro: NDArray,
                         gyro_valid: NDArray | None, params: FilterParams,
                         frame_ts: NDArray, frames, camera: PinholeCamera, *,
                         canvas: tuple[int, int] = (1920, 960), camera_rotation=None,
                         use_kernel: bool | None = None,
                         covariance: bool = False) -> VisualInertialResult:
    """The fused estimate of a recording with camera frames (see the module text):
    IMU stamps ``ts`` ``(N,)``, ``accel``/``gyro`` ``(N, 3)``, ``gyro_valid`` ``(N,)``
    (None: all valid), ``frames`` indexable ``(F, H, W, 3)`` uint8 at ``frame_ts``
    ``(F,)`` (increasing), ``camera`` the pinhole model and ``camera_rotation`` the
    camera-to-body rotation the stitcher assumes (its ``camera_rpy``). With
    ``covariance`` the result's ``cov`` holds the published orientation covariance of
    each sample ``(N, 3, 3)``, rad², world axes."""
    n = len(ts)
    gv = np.ones(n, bool) if gyro_valid is None else np.asarray(gyro_valid, bool)
    f = DelayedFilter(OrientationUKF(params, use_kernel=use_kernel))
    pano = Panorama(camera, *canvas, camera_rotation=camera_rotation)
    reg = IncrementalRegistration(pano)
    out = np.empty((n, 4))
    cov = np.empty((n, 3, 3)) if covariance else None
    cam_q = np.full((len(frame_ts), 4), np.nan)
    k = 0
    while k < len(frame_ts) and frame_ts[k] < ts[0]:
        k += 1                      # before the first estimate: the stitcher drops them
    for i in range(n):
        f.update(float(ts[i]), accel[i], gyro[i], bool(gv[i]))
        out[i] = f.ukf.q
        if cov is not None:
            cov[i] = f.orientation_covariance()
        while k < len(frame_ts) and frame_ts[k] <= ts[i] and i > 0:
            t = float(frame_ts[k])
            w = 0.0 if ts[i] == ts[i - 1] else (t - ts[i - 1]) / (ts[i] - ts[i - 1])
            q_frame = quat.slerp(out[i - 1], out[i], min(max(w, 0.0), 1.0))
            res = reg.step(np.asarray(frames[k]), q_frame)
            cam_q[k] = res.q
            if res.status == Status.REFINED:
                f.add_rotation(t, res.q, rotation_variance(res, camera))
            k += 1
    fusion = f.fusion
    return VisualInertialResult(
        q=out, camera_q=cam_q, panorama=pano, counters=dict(fusion.counters),
        registration=dict(reg.counts), filter_counters=f.ukf.counters,
        map_rotation=fusion.map_rotation() if fusion.frame.anchored else None, filter=f,
        cov=cov)
