"""A simulated magnetometer: the Earth's field seen by a body on a trajectory, with hard
and soft iron, white noise and local disturbances.

Pure core (numpy only). Frames: world ENU (REP 103, z up), **true** north along +y; body
x forward, y left, z up; orientations body→world, scalar-first. Units: tesla (REP 145),
angles in radians inside (``*_deg`` in the arguments), noise density in T/√Hz.

Model, per sample::

    m = S · Rᵀ (B_earth + B_dist(t)) + h + n              T, body frame

* ``B_earth`` (:func:`earth_field`): norm ``field_norm`` (≈ 25–65 µT on Earth), dip
  ``dip_deg`` (positive: the field points down, the northern hemisphere), declination
  ``declination_deg`` (positive: magnetic north east of true north);
* ``B_dist(t)``: :class:`Disturbance` segments — a field added between two times, in the
  world (steel or a magnet near the path) or in the body (a magnet carried along), with
  raised-cosine edges ``ramp`` seconds long (0: a step);
* ``S``: soft iron, a 3×3 matrix near identity; ``h``: hard iron (T, body axes);
* ``n``: white noise of density ``noise_density`` (per-sample σ = density / √dt).

Deterministic for a given ``seed`` (its own random stream: asking for a magnetometer does
not change the simulator's other outputs, which never draw from it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .. import quaternion as quat
from ..errors import UkfOrientationError

__all__ = ["MagError", "Disturbance", "MagSpec", "MagRecording", "earth_field",
           "sample_mag"]


class MagError(UkfOrientationError):
    """A bad magnetometer model parameter."""


@dataclass(frozen=True)
class Disturbance:
    """A local field ``field`` (T, 3) added from ``start`` to ``end`` (s), in the ``world``
    (steel near the path) or the ``body`` frame (a magnet carried along), with
    raised-cosine edges of ``ramp`` seconds (0: a step)."""

    start: float
    end: float
    field: tuple[float, float, float]
    frame: str = "world"
    ramp: float = 0.0

    def __post_init__(self) -> None:
        if self.frame not in ("world", "body"):
            raise MagError(f"disturbance frame must be 'world' or 'body', got {self.frame!r}")
        if not (math.isfinite(self.start) and math.isfinite(self.end) and self.end > self.start):
            raise MagError(f"a disturbance needs start < end (s), got {self.start!r}, "
                           f"{self.end!r}")
        if not (math.isfinite(self.ramp) and 0.0 <= self.ramp <= 0.5 * (self.end - self.start)):
            raise MagError(f"ramp must be in [0, (end - start)/2] s, got {self.ramp!r}")

    def envelope(self, t: NDArray) -> NDArray:
        """0 outside, 1 inside, raised-cosine edges."""
        t = np.asarray(t, dtype=np.float64)
        if self.ramp <= 0.0:
            return ((t >= self.start) & (t < self.end)).astype(np.float64)
        up = np.clip((t - self.start) / self.ramp, 0.0, 1.0)
        down = np.clip((self.end - t) / self.ramp, 0.0, 1.0)
        return 0.25 * (1.0 - np.cos(np.pi * up)) * (1.0 - np.cos(np.pi * down))


@dataclass(frozen=True)
class MagSpec:
    """One magnetometer in one place (see the module text)."""

    field_norm: float = 50e-6                        # T
    dip_deg: float = 60.0
    declination_deg: float = 0.0
    hard_iron: tuple[float, float, float] = (0.0, 0.0, 0.0)        # T, body axes
    soft_iron: tuple[tuple[float, float, float], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0),
                                                         (0.0, 0.0, 1.0))
    noise_density: float = 2e-8                      # T/√Hz (≈ 0.2 µT per sample at 100 Hz)
    rate_hz: float | None = None                     # None: the IMU's stamps
    disturbances: tuple[Disturbance, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.field_norm) and 0.0 < self.field_norm < 1e-3):
            raise MagError(f"field_norm must be in (0, 1e-3) T, got {self.field_norm!r}")
        if not (math.isfinite(self.dip_deg) and -90.0 <= self.dip_deg <= 90.0):
            raise MagError(f"dip_deg must be in [-90, 90], got {self.dip_deg!r}")
        if not (math.isfinite(self.noise_density) and self.noise_density >= 0.0):
            raise MagError(f"noise_density must be >= 0 T/√Hz, got {self.noise_density!r}")
        s = np.asarray(self.soft_iron, dtype=np.float64)
        if s.shape != (3, 3) or not np.isfinite(s).all():
            raise MagError(f"soft_iron must be a finite 3×3 matrix, got {self.soft_iron!r}")
        if np.asarray(self.hard_iron).shape != (3,):
            raise MagError(f"hard_iron must be 3 numbers (T), got {self.hard_iron!r}")
        if self.rate_hz is not None and not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise MagError(f"rate_hz must be > 0, got {self.rate_hz!r}")


@dataclass
class MagRecording:
    """Simulated magnetometer samples and their truth."""

    ts: NDArray[np.float64]              # (M,) s
    mag: NDArray[np.float64]             # (M, 3) T, body frame, as measured
    field_world: NDArray[np.float64]     # (M, 3) T, the field in the world (with disturbances)
    disturbed: NDArray[np.bool_]         # (M,) inside a disturbance
    spec: MagSpec


def earth_field(norm: float = 50e-6, dip_deg: float = 60.0,
                declination_deg: float = 0.0) -> NDArray[np.float64]:
    """The Earth's field in ENU (true north +y), T: horizontal part ``norm·cos(dip)``
    towards magnetic north (``declination_deg`` east of true north), vertical part
    ``−norm·sin(dip)`` (down for a positive dip)."""
    i, d = math.radians(dip_deg), math.radians(declination_deg)
    h = norm * math.cos(i)
    return np.array([h * math.sin(d), h * math.cos(d), -norm * math.sin(i)])


def sample_mag(ts: NDArray, orientation: NDArray, spec: MagSpec | None = None,
               seed: int = 0) -> MagRecording:
    """The magnetometer ``spec`` on a body at body→world ``orientation`` ``(N, 4)`` at
    stamps ``ts`` ``(N,)`` (s). With ``spec.rate_hz`` the samples are at that rate over
    ``ts``'s span (the orientation interpolated); otherwise at ``ts``."""
    spec = spec or MagSpec()
    ts = np.asarray(ts, dtype=np.float64)
    qs = np.asarray(orientation, dtype=np.float64)
    if spec.rate_hz is not None:
        tm = ts[0] + np.arange(int(math.floor((ts[-1] - ts[0]) * spec.rate_hz)) + 1) / spec.rate_hz
        qm = quat.interpolate(ts, qs, tm)
    else:
        tm, qm = ts, qs
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 4801]))
    b_world = np.broadcast_to(earth_field(spec.field_norm, spec.dip_deg,
                                          spec.declination_deg), (tm.size, 3)).copy()
    b_body_extra = np.zeros((tm.size, 3))
    disturbed = np.zeros(tm.size, bool)
    for d in spec.disturbances:
        env = d.envelope(tm)
        disturbed |= env > 0.0
        if d.frame == "world":
            b_world += env[:, None] * np.asarray(d.field)
        else:
            b_body_extra += env[:, None] * np.asarray(d.field)
    body = quat.rotate_inverse(qm, b_world) + b_body_extra
    s = np.asarray(spec.soft_iron, dtype=np.float64)
    dt = np.diff(tm, prepend=tm[0] - (tm[1] - tm[0] if tm.size > 1 else 0.01))
    dt = np.where(dt > 0, dt, np.median(dt[dt > 0]) if (dt > 0).any() else 0.01)
    noise = rng.normal(0.0, 1.0, (tm.size, 3)) * (spec.noise_density / np.sqrt(dt))[:, None]
    mag = body @ s.T + np.asarray(spec.hard_iron, dtype=np.float64) + noise
    return MagRecording(ts=tm, mag=mag, field_world=b_world, disturbed=disturbed, spec=spec)
