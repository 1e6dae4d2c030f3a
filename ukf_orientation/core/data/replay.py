"""What a replay of one recording publishes, in time order: loaded once, shared by the
``player`` node and ``ukf-orientation convert`` (so the two cannot drift apart).

:func:`load_replay` loads the IMU (calibrated: a calibration file with the gyro bias
re-measured over the initial rest period, or with no file (``""`` or ``datasheet``) the
datasheet scales with rest biases, as the command line does:
:func:`~ukf_orientation.core.data.calibration_fit.calibration_for`; the file's name as
:func:`~ukf_orientation.core.data.calibration_files.find_calibration` resolves it), the
Vicon and the camera recording of a set (or explicit files), cuts the ``start`` / ``duration`` / ``max_samples`` slice and merges the streams
into one schedule sorted by stamp (IMU first at equal stamps, then Vicon, then camera).
Camera frames stay one ``(K, H, W, 3)`` view of the loaded array; nothing is converted to
messages here (no ROS types: see :mod:`ukf_orientation.conversions.imu` for that).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .calibration import Calibration, sensor_warnings
from .calibration_fit import calibration_for
from .calibration_files import load_named_calibration
from .datasets import get_set, load_camera, load_imu, load_vicon
from ..errors import UkfOrientationError
from ..timestamps import seconds_to_nanoseconds

__all__ = ["ReplayError", "Replay", "load_replay", "contiguous_frame", "IMU", "VICON",
           "CAMERA"]

#: Event kinds of the schedule (also the tie-break order at equal stamps).
IMU, VICON, CAMERA = 0, 1, 2


class ReplayError(UkfOrientationError):
    """The replay cannot be set up (no source given, an empty slice)."""


@dataclass
class Replay:
    """One recording, sliced, ready to be replayed.

    ``ns`` / ``kind`` / ``index`` (plain lists, one entry per event, sorted by ``ns``): the
    stamp in integer nanoseconds, the stream (:data:`IMU`, :data:`VICON`, :data:`CAMERA`)
    and the index into that stream's arrays."""

    source: str
    calibration: Calibration
    imu_ts: np.ndarray
    accel: np.ndarray
    gyro: np.ndarray
    gyro_valid: np.ndarray
    gt: tuple[np.ndarray, np.ndarray] | None          # (ts, quats w x y z)
    cam: tuple[np.ndarray, np.ndarray, np.ndarray] | None   # (ts, frames (K,H,W,3), sel)
    ns: list[int]
    kind: list[int]
    index: list[int]
    #: what :func:`~ukf_orientation.core.data.calibration.sensor_warnings` says of the recording
    warnings: list[str] = dataclasses.field(default_factory=list)

    @property
    def total(self) -> int:
        return len(self.ns)

    def frame(self, j: int) -> np.ndarray:
        """The ``j``-th camera frame of the slice, ``(H, W, 3)`` uint8, C-contiguous (a view
        when the loaded array already is)."""
        _, frames, sel = self.cam
        return contiguous_frame(frames[sel[j]])

    def counts(self) -> dict[int, int]:
        return {IMU: int(self.imu_ts.size),
                VICON: 0 if self.gt is None else int(self.gt[0].size),
                CAMERA: 0 if self.cam is None else int(self.cam[0].size)}


def contiguous_frame(f: np.ndarray) -> np.ndarray:
    """An ``(H, W, C)`` uint8 frame as a C-contiguous array. A frame of a MATLAB-ordered
    ``cam`` array (Fortran order: each frame one ``(C, W, H)`` block) is transposed plane by
    plane with OpenCV, ~5x faster than numpy's generic gather (0.06 vs 0.29 ms at 320x240)."""
    if f.flags.c_contiguous:
        return f
    if f.ndim == 3 and f.dtype == np.uint8 and f.flags.f_contiguous:
        import cv2

        planes = f.transpose(2, 1, 0)            # C-contiguous (C, W, H)
        return cv2.merge([cv2.transpose(planes[i]) for i in range(planes.shape[0])])
    return np.ascontiguousarray(f)


def _ns_array(ts: np.ndarray) -> np.ndarray:
    return np.array([seconds_to_nanoseconds(t) for t in ts], dtype=np.int64)


def load_replay(*, data_root: str | Path = "", set: int = 1, imu_file: str | Path = "",
                cam_file: str | Path = "", vicon_file: str | Path = "", camera: bool = True,
                ground_truth: bool = True, calibration_file: str | Path = "",
                rest_bias: str = "gyro", start: float = 0.0, duration: float = 0.0,
                max_samples: int = 0,
                who: str = "player") -> Replay:
    """Load and slice one recording (see the module docstring); raises
    :class:`ReplayError` / :class:`~ukf_orientation.core.data.datasets.DatasetError` /
    :class:`~ukf_orientation.core.data.calibration.CalibrationError` with one-line messages."""
    file_cal = load_named_calibration(calibration_file)     # a bad name: said first
    if imu_file:
        imu_path = Path(imu_file)
        cam_path = Path(cam_file) if cam_file else None
        vicon_path = Path(vicon_file) if vicon_file else None
    elif data_root:
        s = get_set(data_root, int(set))
        imu_path = s.imu_path
        cam_path = s.cam_path if s.has_camera else None
        vicon_path = s.vicon_path if s.has_vicon else None
    else:
        raise ReplayError(f"{who}: set 'data_root' (and 'set'), or 'imu_file'")
    if not camera:
        cam_path = None
    if not ground_truth:
        vicon_path = None
    imu = load_imu(imu_path)
    cal = calibration_for(file_cal, imu.counts, imu.ts, rest_bias)
    accel, gyro, frozen = cal.apply(imu.counts)
    warnings = sensor_warnings(imu.counts, frozen)

    t0 = imu.ts[0] + float(start)
    keep = imu.ts >= t0
    if duration > 0:
        keep &= imu.ts <= t0 + float(duration)
    idx = np.flatnonzero(keep)
    if max_samples > 0:
        idx = idx[: int(max_samples)]
    if idx.size == 0:
        raise ReplayError(f"{who}: no IMU samples left in {imu_path} after start="
                          f"{start:g} s, duration={duration:g} s")
    t_lo, t_hi = imu.ts[idx[0]], imu.ts[idx[-1]]
    imu_ts = imu.ts[idx]
    streams = [(imu_ts, IMU)]

    gt = None
    if vicon_path is not None:
        vic = load_vicon(vicon_path)
        sel = (vic.ts >= t_lo) & (vic.ts <= t_hi)
        gt = (vic.ts[sel], vic.quats[sel])
        streams.append((gt[0], VICON))
    cam = None
    if cam_path is not None:
        c = load_camera(cam_path)
        sel = np.flatnonzero((c.ts >= t_lo) & (c.ts <= t_hi))
        cam = (c.ts[sel], c.frames, sel)           # frames stay one (K,H,W,3) view
        streams.append((cam[0], CAMERA))

    ns = np.concatenate([_ns_array(t) for t, _ in streams])
    kind = np.concatenate([np.full(t.size, k, dtype=np.int8) for t, k in streams])
    index = np.concatenate([np.arange(t.size) for t, _ in streams])
    order = np.lexsort((kind, ns))
    return Replay(source=str(imu_path), calibration=cal, imu_ts=imu_ts,
                  accel=np.ascontiguousarray(accel[idx]),
                  gyro=np.ascontiguousarray(gyro[idx]), gyro_valid=~frozen[idx],
                  gt=gt, cam=cam, ns=ns[order].tolist(), kind=kind[order].tolist(),
                  index=index[order].tolist(), warnings=warnings)
