"""Loader of BROAD trials: a real, calibrated IMU with optical ground truth.

BROAD — the Berlin Robust Orientation Estimation Assessment Dataset: D. Laidig, M. Caruso,
A. Cereatti, T. Seel, *BROAD — A Benchmark for Robust Inertial Orientation Estimation*,
Data 6(7), 2021, doi:10.3390/data6070072, licence CC BY 4.0 (cite the paper next to any
figure computed on the files). IMU: myon aktos-t at 285.714 Hz, factory-calibrated; truth:
OptiTrack, synchronised and aligned to the IMU.

One trial is one ``NN_name.npz`` file (``np.load``; float32 except ``fs``):

==============  =========  ==================================================================
array           shape      meaning
==============  =========  ==================================================================
``imu_gyr``     (N, 3)     angular rate, rad/s, IMU frame
``imu_acc``     (N, 3)     specific force, m/s², IMU frame (+g on the up axis at rest)
``imu_mag``     (N, 3)     magnetic field, µT, IMU frame
``opt_quat``    (N, 4)     truth orientation, scalar first ``(w, x, y, z)``, IMU → ENU world
                           (NaN where the markers were lost)
``opt_pos``     (N, 3)     truth position of the IMU, m, ENU (NaN where lost)
``movement``    (N,)       True in the movement phase: errors are computed there only
``fs``          ()         sampling rate, Hz: samples are evenly spaced, t = k / fs
``info``        ()         the trial's description by the dataset's authors (optional here)
==============  =========  ==================================================================

:func:`load_trial` returns a :class:`BroadTrial` in the core's conventions: float64 arrays,
``ts`` seconds from the first sample, the truth a **body→world scalar-first** unit
quaternion (body = the IMU frame; world = ENU, z up — the core's world convention, with a
true heading, unlike the filter's relative one) with NaN rows where it was lost. The
trial's number and name come from the file name, and its motion class from the name
(:func:`motion_class`: ``undisturbed_slow_rotation_with_breaks_B`` → ``slow rotation with
breaks``). :func:`trial_paths` lists a folder's trials, :func:`load_trials` loads them.

Every problem with a folder or a file raises :class:`BroadError` with a one-line message
naming the file, what is wrong and what to do.
"""
from __future__ import annotations

import pickle
import re
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import UkfOrientationError

__all__ = ["BroadError", "BroadTrial", "ARRAYS", "KNOWN_MOTION_CLASSES", "BERLIN_GRAVITY",
           "motion_class", "trial_paths", "load_trial", "load_trials"]

#: The arrays a trial file must hold, with their shapes (N: samples; () a scalar).
ARRAYS: dict[str, tuple] = {
    "imu_gyr": ("N", 3), "imu_acc": ("N", 3), "imu_mag": ("N", 3), "opt_quat": ("N", 4),
    "opt_pos": ("N", 3), "movement": ("N",), "fs": (),
}

#: Motion classes of the BROAD trials (the part of the name between the
#: ``undisturbed_``/``disturbed_`` prefix and the variant suffix). Names outside this list
#: still get a class by the same rule.
KNOWN_MOTION_CLASSES = (
    "slow rotation", "slow rotation with breaks", "fast rotation", "fast rotation with breaks",
    "slow translation", "slow translation with breaks", "fast translation",
    "fast translation with breaks", "slow combined", "slow combined with breaks",
    "fast combined", "fast combined with breaks", "tapping", "vibrating smartphone",
    "stationary magnet", "attached magnet", "office", "mixed",
)

#: Local gravity in Berlin (m/s²), where BROAD was recorded (what the accelerometer should
#: read at rest; the filter's default is standard gravity, 9.80665).
BERLIN_GRAVITY = 9.8128

_FILE_RE = re.compile(r"^(\d+)_([A-Za-z0-9][A-Za-z0-9_\-]*)\.npz$")
_PREFIX_RE = re.compile(r"^(undisturbed|disturbed)_")
# a variant letter (A, B, C) or a distance (1cm, 3cm) at the end of the name
_VARIANT_RE = re.compile(r"_(?:[A-Z]|\d+(?:\.\d+)?cm)$")


class BroadError(UkfOrientationError):
    """A BROAD folder or trial file is missing, unreadable or malformed."""


def motion_class(name: str) -> str:
    """The motion class of a trial name (without its number): the prefix ``undisturbed_``
    or ``disturbed_`` and the variant suffix (``_A``, ``_1cm``) dropped, underscores to
    spaces — ``disturbed_attached_magnet_3cm`` → ``attached magnet``."""
    core = _VARIANT_RE.sub("", _PREFIX_RE.sub("", name))
    return core.replace("_", " ").strip() or name


@dataclass(frozen=True)
class BroadTrial:
    """One BROAD trial in SI units and the core's conventions (see the module text).

    ``ts`` ``(N,)`` s from 0 (``k / fs``); ``accel`` ``(N, 3)`` m/s²; ``gyro`` ``(N, 3)``
    rad/s; ``mag`` ``(N, 3)`` µT (NaN kept); ``quat`` ``(N, 4)`` truth body→ENU,
    scalar-first, unit, NaN rows where lost; ``pos`` ``(N, 3)`` truth position, m, ENU;
    ``movement`` ``(N,)`` bool, the samples that are scored.
    """

    path: Path
    number: int
    name: str
    motion_class: str
    disturbed: bool
    fs: float
    ts: NDArray[np.float64]
    accel: NDArray[np.float64]
    gyro: NDArray[np.float64]
    mag: NDArray[np.float64]
    quat: NDArray[np.float64]
    pos: NDArray[np.float64]
    movement: NDArray[np.bool_]
    info: str = field(default="", repr=False)

    def __len__(self) -> int:
        return int(self.ts.size)

    @property
    def label(self) -> str:
        """``NN_name`` as in the file name."""
        return f"{self.number:02d}_{self.name}"

    @property
    def duration(self) -> float:
        """Seconds from the first to the last sample."""
        return float(self.ts[-1] - self.ts[0]) if len(self) else 0.0

    @property
    def truth_valid(self) -> NDArray[np.bool_]:
        """``(N,)`` True where the truth orientation is known."""
        return np.isfinite(self.quat).all(axis=1)

    @property
    def scored(self) -> NDArray[np.bool_]:
        """``(N,)`` the samples the dataset's metrics use: movement with known truth."""
        return self.movement & self.truth_valid

    def rest_phases(self) -> list[tuple[int, int]]:
        """``[(start, stop), ...]`` sample ranges where ``movement`` is False, in order: the
        rest before the movement, the breaks, the rest at the end."""
        m = np.concatenate([[True], self.movement, [True]])
        edges = np.flatnonzero(np.diff(m.astype(np.int8)))
        return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]

    def first_rest(self) -> slice:
        """The samples before the first movement sample (the whole initial rest)."""
        first = int(np.argmax(self.movement)) if self.movement.any() else len(self)
        return slice(0, first)


# ---- folder ---------------------------------------------------------------------------------
def trial_paths(folder: str | Path) -> list[Path]:
    """The ``NN_name.npz`` files of ``folder``, sorted by trial number (other files, such
    as ``README.md`` and ``MD5SUMS``, are ignored)."""
    folder = Path(folder)
    if not folder.exists():
        raise BroadError(f"{folder}: no such folder; give the folder that holds the BROAD "
                         f"NN_name.npz trial files")
    if not folder.is_dir():
        raise BroadError(f"{folder}: not a folder; give the folder that holds the BROAD "
                         f"NN_name.npz trial files, or load one file with load_trial")
    found: dict[int, Path] = {}
    for p in sorted(folder.iterdir()):
        m = _FILE_RE.match(p.name)
        if not m or not p.is_file():
            continue
        n = int(m.group(1))
        if n in found:
            raise BroadError(f"{folder}: trial {n} twice ({found[n].name} and {p.name}); "
                             f"keep one")
        found[n] = p
    if not found:
        npz = sorted(p.name for p in folder.glob("*.npz"))
        hint = (f" (found {', '.join(npz[:3])}{', ...' if len(npz) > 3 else ''}: name them "
                f"NN_name.npz, e.g. 03_undisturbed_slow_rotation_C.npz)" if npz else "")
        raise BroadError(f"{folder}: no BROAD trial files NN_name.npz{hint}")
    return [found[n] for n in sorted(found)]


def load_trials(folder: str | Path) -> list[BroadTrial]:
    """Every trial of ``folder`` (:func:`trial_paths`), loaded."""
    return [load_trial(p) for p in trial_paths(folder)]


# ---- one file -------------------------------------------------------------------------------
def _reason(exc: BaseException) -> str:
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    if not path.exists():
        raise BroadError(f"{path}: no such file")
    if path.is_dir():
        raise BroadError(f"{path}: is a folder, expected a BROAD NN_name.npz file "
                         f"(trial_paths lists a folder's trials)")
    if path.stat().st_size == 0:
        raise BroadError(f"{path}: the file is empty")
    try:
        z = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError, pickle.UnpicklingError,
            zipfile.BadZipFile) as exc:
        raise BroadError(f"{path}: not a readable .npz file (truncated or another "
                         f"format?): {_reason(exc)}") from None
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise BroadError(f"{path}: holds one bare array, not an .npz archive of "
                         f"{', '.join(ARRAYS)}")
    data: dict[str, np.ndarray] = {}
    with z:
        for k in z.files:
            try:
                data[k] = z[k]
            except ValueError as exc:    # an object array (needs pickle)
                raise BroadError(f"{path}: array {k!r} is not plain numeric data "
                                 f"({_reason(exc)}); BROAD files hold plain arrays") from None
            except (zipfile.BadZipFile, zlib.error, OSError, EOFError) as exc:
                raise BroadError(f"{path}: array {k!r} cannot be read (a truncated or "
                                 f"damaged file?): {_reason(exc)}") from None
    if not data:
        raise BroadError(f"{path}: holds no arrays; expected {', '.join(ARRAYS)}")
    missing = [k for k in ARRAYS if k not in data]
    if missing:
        raise BroadError(f"{path}: missing array(s) {', '.join(map(repr, missing))} "
                         f"(found: {', '.join(sorted(data)) or 'none'})")
    return data


def _check_shape(path: Path, name: str, a: np.ndarray, n: int) -> None:
    want = tuple(n if s == "N" else s for s in ARRAYS[name])
    if a.shape != want:
        shape = "×".join(str(s) for s in ARRAYS[name]) or "a scalar"
        raise BroadError(f"{path}: {name!r} must be {shape} (N = {n} samples), got shape "
                         f"{a.shape}")


def _float(path: Path, name: str, a: np.ndarray) -> NDArray[np.float64]:
    if a.dtype.kind not in "biuf":
        raise BroadError(f"{path}: {name!r} must be numeric, got {a.dtype}")
    return np.ascontiguousarray(a, dtype=np.float64)


def load_trial(path: str | Path) -> BroadTrial:
    """Load one ``NN_name.npz`` trial (see the module text); raises :class:`BroadError`."""
    path = Path(path)
    m = _FILE_RE.match(path.name)
    if path.is_file() and not m:
        raise BroadError(f"{path}: BROAD trial files are named NN_name.npz (e.g. "
                         f"03_undisturbed_slow_rotation_C.npz); rename it")
    data = _read_npz(path)
    if m is None:          # a missing path named oddly: _read_npz has said it is missing
        raise BroadError(f"{path}: not a BROAD trial file name (NN_name.npz)")
    number, name = int(m.group(1)), m.group(2)

    fs_arr = data["fs"]
    if fs_arr.shape not in ((), (1,)) or fs_arr.dtype.kind not in "iuf":
        raise BroadError(f"{path}: 'fs' must be one number (the sampling rate in Hz), got "
                         f"{fs_arr.dtype} of shape {fs_arr.shape}")
    fs = float(fs_arr.reshape(()))
    if not (np.isfinite(fs) and fs > 0):
        raise BroadError(f"{path}: 'fs' must be a positive sampling rate in Hz, got {fs!r}")

    gyr = data["imu_gyr"]
    n = int(gyr.shape[0]) if gyr.ndim >= 1 else 0
    for k in ARRAYS:
        if k != "fs":
            _check_shape(path, k, data[k], n)
    if n < 2:
        raise BroadError(f"{path}: needs at least 2 samples, got {n}")
    gyro = _float(path, "imu_gyr", gyr)
    accel = _float(path, "imu_acc", data["imu_acc"])
    for k, a in (("imu_gyr", gyro), ("imu_acc", accel)):
        bad = ~np.isfinite(a).all(axis=1)
        if bad.any():
            raise BroadError(f"{path}: {k!r} has {int(bad.sum())} non-finite sample(s), "
                             f"first at {int(np.argmax(bad))}; the IMU arrays must be "
                             f"complete")
    mag = _float(path, "imu_mag", data["imu_mag"])
    pos = _float(path, "opt_pos", data["opt_pos"])
    q = _float(path, "opt_quat", data["opt_quat"])
    lost = ~np.isfinite(q).all(axis=1)
    q[lost] = np.nan
    norm = np.linalg.norm(q[~lost], axis=1)
    if norm.size:
        off = np.abs(norm - 1.0)
        if off.max() > 1e-3:
            i = int(np.flatnonzero(~lost)[np.argmax(off)])
            raise BroadError(f"{path}: 'opt_quat' row {i} is not a unit quaternion (norm "
                             f"{norm[np.argmax(off)]:.4g}); expected scalar-first unit "
                             f"quaternions, NaN where lost")
        q[~lost] /= norm[:, None]
    mv = data["movement"]
    if mv.dtype == np.bool_:
        movement = mv.copy()
    elif mv.dtype.kind in "iu" and np.isin(mv, (0, 1)).all():
        movement = mv.astype(np.bool_)
    else:
        raise BroadError(f"{path}: 'movement' must be booleans (True in the movement phase), "
                         f"got {mv.dtype}")
    info = data.get("info")
    info_text = str(info.reshape(())) if isinstance(info, np.ndarray) and info.size == 1 else ""
    ts = np.arange(n, dtype=np.float64) / fs
    return BroadTrial(path=path, number=number, name=name, motion_class=motion_class(name),
                      disturbed=name.startswith("disturbed_"), fs=fs, ts=ts, accel=accel,
                      gyro=gyro, mag=mag, quat=q, pos=pos, movement=movement, info=info_text)
