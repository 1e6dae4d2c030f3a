"""Loaders for ESE650-style recordings (``.mat`` files), with validation.

Layout of a data root (as the course data and our simulator write it)::

    DATA_ROOT/imu/imuRawN.mat      vals: 6×N raw 10-bit ADC counts, rows ax, ay, az, wz, wx, wy
                                   ts:   1×N Unix seconds, strictly increasing
    DATA_ROOT/vicon/viconRotN.mat  rots: 3×3×M rotation matrices, body→world (world z up)
                                   ts:   1×M Unix seconds
    DATA_ROOT/cam/camN.mat         cam:  H×W×3×K uint8 RGB frames
                                   ts:   1×K Unix seconds

Every problem with a file raises :class:`DatasetError` with a one-line message that names
the file and says what is wrong.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .. import quaternion as quat
from ..errors import UkfOrientationError

__all__ = [
    "DatasetError", "ImuRecording", "ViconRecording", "CameraRecording", "DataSet",
    "load_imu", "load_vicon", "load_camera", "find_sets", "get_set", "IMU_CHANNELS", "ADC_MAX",
]

#: Row order of ``vals`` in ``imuRawN.mat``.
IMU_CHANNELS = ("ax", "ay", "az", "wz", "wx", "wy")
#: Largest value of the 10-bit ADC.
ADC_MAX = 1023


class DatasetError(UkfOrientationError):
    """A recording file is missing, unreadable or malformed."""


@dataclass(frozen=True)
class ImuRecording:
    """Raw IMU samples.

    ``counts`` is ``(N, 6)`` float64 raw ADC counts in file row order
    (ax, ay, az, wz, wx, wy); ``ts`` is ``(N,)`` strictly increasing seconds.
    """

    path: Path
    ts: NDArray[np.float64]
    counts: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.ts.size)

    def fingerprint(self) -> str:
        """What identifies this recording whatever its file is called: the first 16 hex
        digits of the SHA-256 of its stamps and counts (float64, in sample order)."""
        import hashlib

        h = hashlib.sha256()
        h.update(np.ascontiguousarray(self.ts, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(self.counts, dtype=np.float64).tobytes())
        return h.hexdigest()[:16]


@dataclass(frozen=True)
class ViconRecording:
    """Ground-truth orientations, NaN frames removed.

    ``rots`` is ``(M, 3, 3)`` body→world matrices; ``quats`` the same as ``(M, 4)``
    scalar-first unit quaternions; ``dropped`` counts the frames skipped as non-finite.
    """

    path: Path
    ts: NDArray[np.float64]
    rots: NDArray[np.float64]
    dropped: int = 0
    quats: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "quats", quat.from_matrix(self.rots))

    def __len__(self) -> int:
        return int(self.ts.size)


@dataclass(frozen=True)
class CameraRecording:
    """Camera frames: ``frames`` is ``(K, H, W, 3)`` uint8 RGB (a view, not a copy,
    of the file's ``H×W×3×K`` array); ``ts`` is ``(K,)`` seconds."""

    path: Path
    ts: NDArray[np.float64]
    frames: NDArray[np.uint8]

    def __len__(self) -> int:
        return int(self.ts.size)


def _loadmat(path: Path, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    import scipy.io

    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such file")
    if path.is_dir():
        raise DatasetError(f"{path}: is a directory, expected a .mat file")
    if path.stat().st_size == 0:
        raise DatasetError(f"{path}: the file is empty")
    try:
        data = scipy.io.loadmat(str(path), variable_names=list(keys))
    except NotImplementedError as exc:  # MATLAB v7.3 (HDF5)
        raise DatasetError(
            f"{path}: MATLAB v7.3 (HDF5) files are not supported; re-save with "
            f"save(..., '-v7') ({exc})") from None
    except Exception as exc:  # scipy raises ValueError, TypeError, OSError, MatReadError...
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DatasetError(
            f"{path}: not a readable MATLAB .mat file (truncated or another format?): "
            f"{reason}") from None
    missing = [k for k in keys if k not in data]
    if missing:
        # `data` holds only the requested names; list what the file really has.
        try:
            found = sorted(name for name, _, _ in scipy.io.whosmat(str(path)))
        except Exception:  # noqa: BLE001 - best effort, the message is what matters
            found = sorted(k for k in data if not k.startswith("__"))
        raise DatasetError(
            f"{path}: missing variable(s) {', '.join(map(repr, missing))}"
            f" (found: {', '.join(found) if found else 'none'})")
    return data


def _numeric(path: Path, name: str, a: np.ndarray) -> np.ndarray:
    if not isinstance(a, np.ndarray) or a.dtype.kind not in "biuf":
        kind = a.dtype if isinstance(a, np.ndarray) else type(a).__name__
        raise DatasetError(f"{path}: '{name}' must be a numeric array, got {kind}")
    if a.size == 0:
        raise DatasetError(f"{path}: '{name}' is empty")
    return a


def _vector(path: Path, name: str, a: np.ndarray) -> NDArray[np.float64]:
    a = _numeric(path, name, a)
    if a.ndim > 2 or (a.ndim == 2 and min(a.shape) != 1):
        raise DatasetError(f"{path}: '{name}' must be a 1×N vector, got shape {a.shape}")
    return a.astype(np.float64).ravel()


def _stamps(path: Path, ts: np.ndarray, n: int | None = None) -> NDArray[np.float64]:
    t = _vector(path, "ts", ts)
    if n is not None and t.size != n:
        raise DatasetError(f"{path}: 'ts' has {t.size} stamps but the data has {n} samples")
    bad = ~np.isfinite(t)
    if bad.any():
        raise DatasetError(
            f"{path}: 'ts' has {int(bad.sum())} non-finite stamp(s), first at index "
            f"{int(np.argmax(bad))}")
    d = np.diff(t)
    if (d <= 0).any():
        i = int(np.argmax(d <= 0))
        what = "repeats" if d[i] == 0 else "goes back"
        raise DatasetError(
            f"{path}: 'ts' must increase strictly; it {what} at index {i + 1} "
            f"({t[i]:.6f} -> {t[i + 1]:.6f}), {int((d <= 0).sum())} such step(s)")
    return t


def load_imu(path: str | Path) -> ImuRecording:
    """Load ``imuRawN.mat``; see the module docstring for the layout."""
    path = Path(path)
    data = _loadmat(path, ("vals", "ts"))
    vals = _numeric(path, "vals", data["vals"])
    if vals.ndim != 2 or vals.shape[0] != 6:
        raise DatasetError(
            f"{path}: 'vals' must be 6×N (rows {', '.join(IMU_CHANNELS)}), got shape {vals.shape}")
    counts = vals.astype(np.float64).T.copy()
    bad = ~np.isfinite(counts)
    if bad.any():
        rows = np.flatnonzero(bad.any(axis=1))
        raise DatasetError(
            f"{path}: 'vals' has {int(bad.sum())} non-finite value(s) in {rows.size} "
            f"sample(s), first at sample {int(rows[0])}")
    if counts.min() < 0 or counts.max() > ADC_MAX:
        raise DatasetError(
            f"{path}: 'vals' must be raw 10-bit counts in [0, {ADC_MAX}], got values in "
            f"[{counts.min():g}, {counts.max():g}]")
    ts = _stamps(path, data["ts"], counts.shape[0])
    return ImuRecording(path=path, ts=ts, counts=counts)


def load_vicon(path: str | Path) -> ViconRecording:
    """Load ``viconRotN.mat``; frames with non-finite entries are skipped (counted)."""
    path = Path(path)
    data = _loadmat(path, ("rots", "ts"))
    rots = _numeric(path, "rots", data["rots"])
    if rots.ndim == 2 and rots.shape == (3, 3):
        rots = rots[:, :, None]
    if rots.ndim != 3 or rots.shape[:2] != (3, 3):
        raise DatasetError(f"{path}: 'rots' must be 3×3×M, got shape {rots.shape}")
    r = np.moveaxis(rots.astype(np.float64), 2, 0)
    ts = _vector(path, "ts", data["ts"])
    if ts.size != r.shape[0]:
        raise DatasetError(f"{path}: 'ts' has {ts.size} stamps but 'rots' has {r.shape[0]} frames")
    ok = np.isfinite(r).all(axis=(1, 2)) & np.isfinite(ts)
    if not ok.any():
        raise DatasetError(f"{path}: every frame is non-finite")
    r, ts = r[ok], ts[ok]
    ortho = np.abs(np.einsum("nji,njk->nik", r, r) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(r)
    if (ortho > 1e-2).any() or (det < 0.5).any():
        i = int(np.argmax((ortho > 1e-2) | (det < 0.5)))
        raise DatasetError(
            f"{path}: 'rots' frame {i} is not a rotation matrix (|RᵀR - I| = {ortho[i]:.3g}, "
            f"det = {det[i]:.3g})")
    ts = _stamps(path, ts)
    return ViconRecording(path=path, ts=ts, rots=r, dropped=int((~ok).sum()))


def load_camera(path: str | Path) -> CameraRecording:
    """Load ``camN.mat`` (``cam`` H×W×3×K uint8 RGB, ``ts`` 1×K)."""
    path = Path(path)
    data = _loadmat(path, ("cam", "ts"))
    cam = data["cam"]
    if not isinstance(cam, np.ndarray) or cam.dtype != np.uint8:
        kind = cam.dtype if isinstance(cam, np.ndarray) else type(cam).__name__
        raise DatasetError(f"{path}: 'cam' must be uint8 RGB frames, got {kind}")
    if cam.ndim == 3 and cam.shape[2] == 3:
        cam = cam[..., None]
    if cam.ndim != 4 or cam.shape[2] != 3:
        raise DatasetError(f"{path}: 'cam' must be H×W×3×K RGB frames, got shape {cam.shape}")
    if cam.size == 0:
        raise DatasetError(f"{path}: 'cam' is empty")
    frames = np.moveaxis(cam, 3, 0)
    ts = _stamps(path, data["ts"], frames.shape[0])
    return CameraRecording(path=path, ts=ts, frames=frames)


_SET_RE = re.compile(r"imuRaw(\d+)\.mat$")


@dataclass(frozen=True)
class DataSet:
    """One numbered set under a data root; the files that exist for it."""

    root: Path
    number: int

    @property
    def imu_path(self) -> Path:
        return self.root / "imu" / f"imuRaw{self.number}.mat"

    @property
    def vicon_path(self) -> Path:
        return self.root / "vicon" / f"viconRot{self.number}.mat"

    @property
    def cam_path(self) -> Path:
        return self.root / "cam" / f"cam{self.number}.mat"

    @property
    def has_vicon(self) -> bool:
        return self.vicon_path.is_file()

    @property
    def has_camera(self) -> bool:
        return self.cam_path.is_file()

    def imu(self) -> ImuRecording:
        return load_imu(self.imu_path)

    def vicon(self) -> ViconRecording:
        return load_vicon(self.vicon_path)

    def camera(self) -> CameraRecording:
        return load_camera(self.cam_path)


def find_sets(root: str | Path, *, with_vicon: bool = False) -> list[DataSet]:
    """Sets under ``root`` (those with ``imu/imuRawN.mat``), sorted by number."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: no such data directory")
    imu_dir = root / "imu"
    if not imu_dir.is_dir():
        raise DatasetError(f"{root}: no 'imu' folder (expected {imu_dir}/imuRawN.mat)")
    _refuse_padded_numbers(root)
    sets = sorted(
        (DataSet(root, int(m.group(1))) for p in imu_dir.iterdir()
         if (m := _SET_RE.match(p.name))),
        key=lambda s: s.number)
    if with_vicon:
        sets = [s for s in sets if s.has_vicon]
    if not sets:
        what = "with Vicon ground truth " if with_vicon else ""
        raise DatasetError(f"{root}: no data sets {what}found (imu/imuRawN.mat)")
    return sets


_PADDED_RE = {"imu": re.compile(r"imuRaw(0+\d+)\.mat$"),
              "vicon": re.compile(r"viconRot(0+\d+)\.mat$"),
              "cam": re.compile(r"cam(0+\d+)\.mat$")}


def _refuse_padded_numbers(root: Path) -> None:
    """A set number written with a leading zero (``imuRaw01.mat``) is refused: the set
    files are named ``imuRaw1.mat``, and beside an ``imuRaw1.mat`` it would be the same
    set twice."""
    for folder, pattern in _PADDED_RE.items():
        d = root / folder
        if not d.is_dir():
            continue
        for p in sorted(d.iterdir()):
            m = pattern.match(p.name)
            if not m:
                continue
            canonical = p.name.replace(m.group(1), str(int(m.group(1))), 1)
            if (d / canonical).exists():
                raise DatasetError(f"{p}: set {int(m.group(1))} twice ({p.name} and "
                                   f"{canonical}); keep one")
            raise DatasetError(f"{p}: set numbers have no leading zeros; rename it "
                               f"{canonical}")


def get_set(root: str | Path, number: int) -> DataSet:
    """The set ``number`` under ``root``; raises if its IMU file is missing."""
    s = DataSet(Path(root), int(number))
    if not s.imu_path.is_file():
        have = ", ".join(str(x.number) for x in find_sets(root))
        raise DatasetError(f"{s.imu_path}: no such file (sets available: {have})")
    return s
