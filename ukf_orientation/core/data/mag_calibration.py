"""A magnetometer's hard and soft iron, fitted from a rotation (an ellipsoid fit), and the
calibration file.

Model (body frame, tesla): a reading is ``m = A b + h``, with ``b`` the field at the
sensor (the Earth's, constant in the world, turned with the body), ``h`` the hard iron (a
body-fixed offset) and ``A`` the soft iron (a 3×3 matrix near identity). Over a rotation
the readings then lie on an ellipsoid ``(m − h)ᵀ M (m − h) = 1`` with ``M = (A Aᵀ)⁻¹/|b|²``;
the calibration is ::

    m_cal = S (m − h),     S = r · M^{1/2}   (symmetric),   r = (det M)^{−1/6}

so the calibrated field lies on a sphere of radius ``r`` (the geometric mean of the
ellipsoid's radii: the field's norm up to the scale soft iron may hide). ``S`` is
``A⁻¹`` up to that scale and up to a rotation, which norms cannot see; with a symmetric
``A`` (what soft iron physically is, to first order) ``S = det(A)^{1/3} A⁻¹``.

The fit (:func:`fit_mag_calibration`): the readings centred on their mean and scaled by
their RMS spread (so that the normal equations are well conditioned whatever the units),
the nine coefficients of a general quadric ``xᵀ Q x + vᵀ x = 1`` by least squares (an SVD
solve), refused when ``Q`` is not positive definite (not an ellipsoid). Before that, the
rotation must have covered enough directions: the smallest eigenvalue of the scatter
``E[u uᵀ]`` of the readings' unit directions about their centre (1/3 for a full sphere,
0 for a turn about one axis) at least :data:`MIN_COVERAGE`, and at least
:data:`MIN_SAMPLES` readings; after the fit the directions of ``m_cal`` are checked the same
way, and the misfit reported.

The file (YAML, first line ``# ukf_orientation magnetometer calibration``)::

    mag_bias: [hx, hy, hz]          # T, body axes: subtracted first
    mag_soft_iron: [[...], [...], [...]]   # 3×3, row-major: applied to m − h
    field_norm: 4.9e-05             # T: |m_cal| over the fit (informative)
    residual: 0.004                 # RMS of |m_cal|/field_norm − 1 over the fit
    coverage: 0.29                  # smallest eigenvalue of E[u uᵀ] (1/3: every direction)
    samples: 1500
    source: "..."                   # what it was fitted from

The ukf node takes it (``mag_calibration_file``) and ``ukf-orientation estimate``
(``--mag-calibration``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import UkfOrientationError

__all__ = ["MagCalibrationError", "MagCalibration", "fit_mag_calibration", "coverage",
           "MIN_COVERAGE", "MIN_SAMPLES", "HEADER"]

#: First line of a magnetometer calibration file (the output policy recognises it).
HEADER = "# ukf_orientation magnetometer calibration"
#: The smallest eigenvalue of the directions' scatter a fit needs (1/3: a full sphere).
MIN_COVERAGE = 0.05
#: Fewest readings a fit needs.
MIN_SAMPLES = 50


class MagCalibrationError(UkfOrientationError):
    """A magnetometer calibration that cannot be fitted, read or used."""


def coverage(m: NDArray[np.float64], centre: NDArray[np.float64]) -> float:
    """Smallest eigenvalue of ``E[u uᵀ]``, ``u`` the unit directions of ``m − centre``:
    1/3 when the readings cover every direction evenly, near 0 when they stay in a plane
    or a cone (a turn about one axis)."""
    d = np.asarray(m, dtype=np.float64) - centre
    n = np.linalg.norm(d, axis=1)
    u = d[n > 0] / n[n > 0, None]
    if u.shape[0] == 0:
        return 0.0
    return float(np.linalg.eigvalsh(u.T @ u / u.shape[0])[0])


@dataclass(frozen=True)
class MagCalibration:
    """Hard iron ``bias`` (T, body axes) and soft iron ``soft_iron`` (3×3):
    ``m_cal = soft_iron @ (m − bias)``; the rest describes the fit."""

    bias: tuple[float, float, float]
    soft_iron: tuple[tuple[float, float, float], ...]
    field_norm: float = float("nan")
    residual: float = float("nan")
    coverage: float = float("nan")
    samples: int = 0
    source: str = ""

    def apply(self, m) -> NDArray[np.float64]:
        """Calibrated readings (T): ``(N, 3)`` or ``(3,)`` like ``m``."""
        m = np.asarray(m, dtype=np.float64)
        return (m - np.asarray(self.bias)) @ np.asarray(self.soft_iron).T

    def to_dict(self) -> dict:
        return {"mag_bias": [float(x) for x in self.bias],
                "mag_soft_iron": [[float(x) for x in row] for row in self.soft_iron],
                "field_norm": float(self.field_norm), "residual": float(self.residual),
                "coverage": float(self.coverage), "samples": int(self.samples),
                "source": str(self.source)}

    def save(self, path: str | Path) -> None:
        """Write the file (atomically; see the module text)."""
        import yaml

        from ..atomic import atomic_open

        text = (f"{HEADER}: mag_bias in tesla (body axes, subtracted first), mag_soft_iron\n"
                f"# 3x3 applied to (m - mag_bias). See ukf_orientation.core.data.mag_calibration.\n")
        text += yaml.safe_dump(self.to_dict(), sort_keys=False)
        with atomic_open(path, "w") as fh:
            fh.write(text)

    @classmethod
    def load(cls, path: str | Path) -> "MagCalibration":
        """Read a file written by :meth:`save` (or by hand: ``mag_bias`` and
        ``mag_soft_iron`` are needed, the soft iron defaults to identity);
        :class:`MagCalibrationError` with one line for anything wrong."""
        import yaml

        from ..yaml_numbers import safe_load

        path = Path(path)
        if not path.is_file():
            raise MagCalibrationError(f"{path}: no such magnetometer calibration file")
        try:
            d = safe_load(path.read_text())
        except (yaml.YAMLError, UnicodeDecodeError) as exc:
            raise MagCalibrationError(f"{path}: not valid YAML "
                                      f"({str(exc).splitlines()[0]})") from None
        if not isinstance(d, dict) or "mag_bias" not in d:
            raise MagCalibrationError(f"{path}: not a magnetometer calibration (needs "
                                      f"mag_bias [T] and mag_soft_iron 3x3)")
        unknown = sorted(str(k) for k in d if k not in _FIELDS)
        if unknown:
            raise MagCalibrationError(f"{path}: unknown key(s) {', '.join(unknown)} (known: "
                                      f"{', '.join(_FIELDS)})")
        info = _informative_fields(path, d)
        bias = _numbers(path, "mag_bias", d["mag_bias"], (3,),
                        "3 numbers (T, body x, y, z)")
        soft = _numbers(path, "mag_soft_iron", d.get("mag_soft_iron", np.eye(3).tolist()),
                        (3, 3), "3 rows of 3 numbers (a 3x3 matrix)")
        if abs(np.linalg.det(soft)) < 1e-6:
            raise MagCalibrationError(f"{path}: mag_soft_iron is singular")
        if np.abs(bias).max() > 0.01:
            raise MagCalibrationError(f"{path}: mag_bias {bias.tolist()} is above 0.01 T: "
                                      f"is it in tesla?")
        return cls(tuple(map(float, bias)), tuple(tuple(map(float, r)) for r in soft),
                   **info)


#: The keys of the file, in the order :meth:`MagCalibration.to_dict` writes them.
_FIELDS = ("mag_bias", "mag_soft_iron", "field_norm", "residual", "coverage", "samples",
           "source")
#: The informative keys that are numbers: key → (what it is, lowest value, whole number).
_NUMBERS = {"field_norm": ("a number > 0 (T, |m_cal| over the fit)", 0.0, False),
            "residual": ("a number >= 0 (RMS of |m_cal| / field_norm - 1)", 0.0, False),
            "coverage": ("a number in [0, 1/3] (the fit's direction coverage)", 0.0, False),
            "samples": ("a whole number >= 0 (readings fitted)", 0, True)}


def _numbers(path: Path, key: str, value, shape: tuple, expected: str) -> NDArray[np.float64]:
    """``value`` as a finite array of ``shape``; :class:`MagCalibrationError` naming the
    file, the key and ``expected`` otherwise (strings, booleans and nulls are not numbers,
    though numpy would turn "1" or true into one)."""
    def flat(v):
        return [x for item in v for x in flat(item)] if isinstance(v, list) else [v]

    items = flat(value) if isinstance(value, list) else None
    ok = items is not None and all(
        isinstance(x, (int, float)) and not isinstance(x, bool) for x in items)
    arr = np.asarray(value, dtype=np.float64) if ok else None
    if arr is None or arr.shape != shape or not np.isfinite(arr).all():
        raise MagCalibrationError(f"{path}: '{key}' must be {expected}, finite, got "
                                  f"{value!r}")
    return arr


def _informative_fields(path: Path, d: dict) -> dict:
    """``field_norm``, ``residual``, ``coverage``, ``samples`` and ``source`` of a file's
    mapping ``d`` as :class:`MagCalibration` takes them (absent: NaN, 0, the file's name);
    :class:`MagCalibrationError` naming the file, the key and what was expected for a value
    of another type or out of range (``field_norm: ~``, ``samples: many``)."""
    out: dict = {"source": str(d.get("source", path))}
    if not isinstance(d.get("source", ""), str):
        raise MagCalibrationError(f"{path}: 'source' must be a string (what the calibration "
                                  f"was fitted from), got {d['source']!r}")
    for key, (expected, low, whole) in _NUMBERS.items():
        if key not in d:
            out[key] = 0 if whole else math.nan
            continue
        v = d[key]
        ok = isinstance(v, int) if whole else isinstance(v, (int, float))
        # NaN (.nan): not known, as save() writes a calibration that was not fitted.
        ok = ok and not isinstance(v, bool) and (math.isnan(v) or (math.isfinite(v) and (
            v > low if key == "field_norm" else v >= low)))
        if key == "coverage" and ok:
            ok = v <= 1.0 / 3.0 + 1e-9
        if not ok:
            raise MagCalibrationError(f"{path}: '{key}' must be {expected}, or left out; "
                                      f"got {v!r}")
        out[key] = int(v) if whole else float(v)
    return out


def fit_mag_calibration(m, *, source: str = "") -> MagCalibration:
    """Hard and soft iron from readings ``m`` ``(N, 3)`` (T) taken while the sensor turned
    through many orientations in a constant field (see the module text);
    :class:`MagCalibrationError` with what to do when they do not allow it."""
    m = np.asarray(m, dtype=np.float64).reshape(-1, 3)
    m = m[np.isfinite(m).all(axis=1)]
    if m.shape[0] < MIN_SAMPLES:
        raise MagCalibrationError(f"only {m.shape[0]} finite magnetometer readings: a fit "
                                  f"needs at least {MIN_SAMPLES}, taken while turning the "
                                  f"sensor through all orientations")
    mean = m.mean(axis=0)
    spread = float(np.sqrt(np.mean(np.sum((m - mean) ** 2, axis=1))))
    if not spread > 0:
        raise MagCalibrationError("the magnetometer readings do not change: turn the sensor "
                                  "through all orientations while recording")
    cov0 = coverage(m, mean)
    if cov0 < MIN_COVERAGE:
        raise MagCalibrationError(_not_covered(cov0))
    x = (m - mean) / spread
    X, Y, Z = x[:, 0], x[:, 1], x[:, 2]
    D = np.stack([X * X, Y * Y, Z * Z, 2 * X * Y, 2 * X * Z, 2 * Y * Z, X, Y, Z], axis=1)
    coef, *_ = np.linalg.lstsq(D, np.ones(x.shape[0]), rcond=None)
    a, b, c, d, e, f, g, h, i = coef
    Q = np.array([[a, d, e], [d, b, f], [e, f, c]])
    v = np.array([g, h, i])
    w, V = np.linalg.eigh(Q)
    if not w[0] > 0:
        raise MagCalibrationError("the readings do not lie on an ellipsoid (a disturbed "
                                  "field, a moving magnet, or too little rotation): record "
                                  "again away from steel, turning through all orientations")
    centre = -0.5 * np.linalg.solve(Q, v)
    k = 1.0 + centre @ Q @ centre
    if not k > 0:
        raise MagCalibrationError("the readings do not lie on an ellipsoid")
    M = Q / k                                  # (x - centre)ᵀ M (x - centre) = 1
    w = w / k
    root = V @ np.diag(np.sqrt(w)) @ V.T        # M^{1/2}
    radius = float(np.prod(w) ** (-1.0 / 6.0))
    S = radius * root                           # normalised units: |S (x − centre)| = radius
    bias = mean + spread * centre               # back to tesla; S is scale-free
    cal_m = (m - bias) @ S.T
    norms = np.linalg.norm(cal_m, axis=1)
    field = float(np.mean(norms))
    cov1 = coverage(cal_m, np.zeros(3))
    if cov1 < MIN_COVERAGE:
        raise MagCalibrationError(_not_covered(cov1))
    resid = float(np.sqrt(np.mean((norms / field - 1.0) ** 2)))
    return MagCalibration(tuple(map(float, bias)), tuple(tuple(map(float, r)) for r in S),
                          field, resid, cov1, int(m.shape[0]), source)


def _not_covered(c: float) -> str:
    return (f"the rotation does not cover enough directions (coverage {c:.3f}, needs "
            f"{MIN_COVERAGE}; 1/3 is every direction): a turn about one axis leaves the "
            f"offset along it unknown. Record again turning the sensor through all "
            f"orientations (figure eights, each face up in turn)")
