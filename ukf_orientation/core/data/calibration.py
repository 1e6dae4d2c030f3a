"""Raw 10-bit IMU counts → SI units in body axes, and the calibration that does it.

Body frame (REP 103): x forward (the camera's optical axis), y left, z up. At rest the
calibrated accelerometer reads the specific force ``+g`` on body z (9.80665 m/s²).

The raw file rows are ``ax, ay, az, wz, wx, wy``. Per body axis ``i``::

    accel_i [m/s²]  = (counts_ai - accel_bias_i) * accel_scale_i
    gyro_i  [rad/s] = (counts_wi - gyro_bias_i)  * gyro_scale_i

Scales are signed: the accelerometer's x and y read with reversed sign, so their datasheet
scales are negative. Datasheet sensitivities: Vref 3300 mV over 1023 counts, accelerometer
330 mV/g, gyro (4× outputs) 3.33 mV/(°/s).

Known fault: the three gyro channels sometimes freeze together at about
``(wx, wy, wz) = (382.6, 383.7, 382.0)`` counts for 1–3 s while the body moves. Such
samples carry no information; :meth:`Calibration.frozen_samples` flags them so the filter
treats the gyro as missing there.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import UkfOrientationError

__all__ = [
    "CalibrationError", "Calibration", "GRAVITY", "VREF_MV", "ADC_COUNTS", "ACCEL_MV_PER_G",
    "GYRO_MV_PER_DPS", "detect_rest", "GYRO_ROWS", "ACCEL_ROWS", "sensor_warnings",
]

#: Standard gravity, m/s².
GRAVITY = 9.80665
VREF_MV = 3300.0
ADC_COUNTS = 1023.0
ACCEL_MV_PER_G = 330.0
GYRO_MV_PER_DPS = 3.33
#: Rows of the raw ``vals`` holding body x, y, z of each sensor.
ACCEL_ROWS = (0, 1, 2)
GYRO_ROWS = (4, 5, 3)

#: Accepted |scale| / datasheet sensitivity, both sensors.
SCALE_RATIO = (0.25, 4.0)
_ACCEL_COUNT = VREF_MV / ADC_COUNTS / ACCEL_MV_PER_G * GRAVITY          # m/s² per count
_GYRO_COUNT = math.radians(VREF_MV / ADC_COUNTS / GYRO_MV_PER_DPS)       # rad/s per count
#: Rest-period values used when no rest period can be found (typical of the sensor).
_TYPICAL_ACCEL_BIAS = (511.0, 501.0, 605.9 - GRAVITY / _ACCEL_COUNT)
_TYPICAL_GYRO_BIAS = (373.6, 375.4, 369.6)


class CalibrationError(UkfOrientationError):
    """A calibration file or value is missing, malformed or unusable."""


def _is_number(v: object) -> bool:
    return (isinstance(v, (int, float, np.integer, np.floating))
            and not isinstance(v, (bool, np.bool_)))


def _vec3(name: str, value: object) -> tuple[float, float, float]:
    # Only real numbers: numpy would silently turn "511" or true into 511.0 or 1.0.
    if isinstance(value, np.ndarray):
        items = value.reshape(-1).tolist() if value.dtype.kind in "iuf" else None
    elif isinstance(value, (list, tuple)):
        items = list(value)
    else:
        items = None
    if items is None or not all(_is_number(v) for v in items):
        raise CalibrationError(f"'{name}' must be a list of 3 numbers, got {value!r}")
    arr = np.asarray(items, dtype=np.float64)
    if arr.size != 3:
        raise CalibrationError(f"'{name}' must be a list of 3 numbers, got {value!r}")
    if not np.isfinite(arr).all():
        raise CalibrationError(f"'{name}' must be finite, got {value!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def _fitted_on(value: object) -> tuple[tuple[str, str], ...]:
    """``fitted_on`` as ``((label, fingerprint), ...)``, from a mapping or pairs."""
    items = value.items() if isinstance(value, dict) else value
    try:
        pairs = tuple((k, v) for k, v in items)
    except (TypeError, ValueError):
        pairs = None
    if pairs is None or not all(isinstance(k, (str, int)) and not isinstance(k, bool)
                                and isinstance(v, str) and v for k, v in pairs):
        raise CalibrationError(f"'fitted_on' must map set labels to recording fingerprints "
                               f"(strings), got {value!r}")
    return tuple((str(k), v) for k, v in pairs)


@dataclass(frozen=True)
class Calibration:
    """Per-axis bias (counts) and signed scale (SI per count) of both sensors, body x, y, z.

    ``source`` says where it came from (``datasheet``, ``factory``, a file name).
    ``gyro_scale_std`` is how well the gyro scales are known (relative, 1σ); when set, the
    filter starts its gyro-scale-error state with that uncertainty instead of
    ``FilterParams.initial_scale_std`` (see :func:`ukf_orientation.core.filter.ukf.params_for`).
    ``None`` (the datasheet) leaves the filter's default. ``fitted_on`` names the
    recordings a fitted calibration was fitted on (``calibrate`` writes it): ``(set label,
    fingerprint)`` pairs, the fingerprint of each IMU recording's content
    (:meth:`~ukf_orientation.core.data.datasets.ImuRecording.fingerprint`), so that a
    score on one of them is known to be in-sample whatever its file is called; empty for
    a calibration not fitted on recordings (a YAML mapping ``label: fingerprint``).
    """

    accel_bias: tuple[float, float, float] = _TYPICAL_ACCEL_BIAS
    accel_scale: tuple[float, float, float] = (-_ACCEL_COUNT, -_ACCEL_COUNT, _ACCEL_COUNT)
    gyro_bias: tuple[float, float, float] = _TYPICAL_GYRO_BIAS
    gyro_scale: tuple[float, float, float] = (_GYRO_COUNT, _GYRO_COUNT, _GYRO_COUNT)
    gyro_freeze: tuple[float, float, float] = (382.6, 383.7, 382.0)
    gyro_freeze_tolerance: float = 1.5
    gyro_scale_std: float | None = None
    source: str = "datasheet"
    fitted_on: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "fitted_on", _fitted_on(self.fitted_on))
        for name in ("accel_bias", "accel_scale", "gyro_bias", "gyro_scale", "gyro_freeze"):
            object.__setattr__(self, name, _vec3(name, getattr(self, name)))
        for name in ("accel_scale", "gyro_scale"):
            if min(abs(v) for v in getattr(self, name)) < 1e-9:
                raise CalibrationError(f"'{name}' must be non-zero on every axis")
        # A scale far from the sensor's sensitivity is a unit or typing mistake (deg for
        # rad is 57x, g for m/s² 9.8x); fitted scales sit within 10 % of the datasheet.
        for name, nominal, unit in (("accel_scale", _ACCEL_COUNT, "m/s² per count"),
                                    ("gyro_scale", _GYRO_COUNT, "rad/s per count")):
            ratio = [abs(v) / nominal for v in getattr(self, name)]
            if not all(SCALE_RATIO[0] <= r <= SCALE_RATIO[1] for r in ratio):
                worst = max(ratio, key=lambda r: max(r, 1 / r))
                raise CalibrationError(
                    f"'{name}' {list(getattr(self, name))} is {worst:.3g}x the datasheet "
                    f"sensitivity ({nominal:.4g} {unit}); a calibration must be within "
                    f"{SCALE_RATIO[0]:g}-{SCALE_RATIO[1]:g}x of it (wrong units?)")
        # Raw counts of a 10-bit ADC, with half a range of margin (a rest reading taken
        # from a dead channel puts the zero-g accel bias 102 counts below 0).
        lo, hi = -ADC_COUNTS / 2, 1.5 * ADC_COUNTS
        for name in ("accel_bias", "gyro_bias", "gyro_freeze"):
            if not all(lo <= v <= hi for v in getattr(self, name)):
                raise CalibrationError(
                    f"'{name}' {list(getattr(self, name))} must be raw counts of the 10-bit "
                    f"ADC (within [{lo:g}, {hi:g}])")
        tol = self.gyro_freeze_tolerance
        if not (isinstance(tol, (int, float)) and not isinstance(tol, bool)
                and math.isfinite(tol) and tol >= 0):
            raise CalibrationError(f"'gyro_freeze_tolerance' must be a number >= 0, got {tol!r}")
        sd = self.gyro_scale_std
        if sd is not None and not (isinstance(sd, (int, float)) and not isinstance(sd, bool)
                                   and math.isfinite(sd) and 1e-8 <= sd <= 1.0):
            raise CalibrationError(
                f"'gyro_scale_std' must be a number in [1e-8, 1] or absent, got {sd!r}")
        if not isinstance(self.source, str):
            raise CalibrationError(f"'source' must be a string, got {self.source!r}")

    # ---- conversion -------------------------------------------------------------------
    def accel(self, counts: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(N, 6)`` raw rows → ``(N, 3)`` specific force, m/s², body frame."""
        c = np.asarray(counts, dtype=np.float64)[..., ACCEL_ROWS]
        return (c - np.asarray(self.accel_bias)) * np.asarray(self.accel_scale)

    def gyro(self, counts: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(N, 6)`` raw rows → ``(N, 3)`` angular velocity, rad/s, body frame."""
        c = np.asarray(counts, dtype=np.float64)[..., GYRO_ROWS]
        return (c - np.asarray(self.gyro_bias)) * np.asarray(self.gyro_scale)

    def frozen_samples(self, counts: NDArray[np.float64]) -> NDArray[np.bool_]:
        """``(N,)`` True for the samples whose three gyro channels all sit at the freeze
        signature ``gyro_freeze`` (counts, within ``gyro_freeze_tolerance``): the gyro is
        frozen there and carries no information."""
        c = np.asarray(counts, dtype=np.float64)[..., GYRO_ROWS]
        return np.all(np.abs(c - np.asarray(self.gyro_freeze)) <= self.gyro_freeze_tolerance,
                      axis=-1)

    def apply(self, counts: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
        """``(accel m/s², gyro rad/s, frozen mask)`` for ``(N, 6)`` raw counts."""
        return self.accel(counts), self.gyro(counts), self.frozen_samples(counts)

    # ---- construction -----------------------------------------------------------------
    @classmethod
    def datasheet(cls) -> "Calibration":
        """Datasheet sensitivities with typical biases (no data used)."""
        return cls()

    @classmethod
    def from_rest(cls, counts: NDArray[np.float64], ts: NDArray[np.float64],
                  base: "Calibration | None" = None) -> "Calibration":
        """``base`` (default: datasheet) with biases measured over the initial rest period.

        The gyro bias is the mean rest reading. The accelerometer bias assumes the body is
        level at rest: x and y read zero and z reads ``+g``.
        """
        base = base or cls.datasheet()
        rest = detect_rest(counts, ts)
        if rest < 20:
            return replace(base, source=f"{base.source} (no rest period found: typical biases)")
        c = np.asarray(counts, dtype=np.float64)[:rest]
        gyro_bias = c[:, GYRO_ROWS].mean(axis=0)
        acc = c[:, ACCEL_ROWS].mean(axis=0)
        acc_bias = acc - np.array([0.0, 0.0, GRAVITY]) / np.asarray(base.accel_scale)
        return replace(base, gyro_bias=tuple(gyro_bias), accel_bias=tuple(acc_bias),
                       source=f"{base.source} + rest biases ({ts[rest - 1] - ts[0]:.1f} s)")

    # ---- YAML -------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """The YAML fields (``fitted_on`` only when there is one: as a mapping)."""
        d = asdict(self)
        fitted = d.pop("fitted_on")
        out = {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}
        if fitted:
            out["fitted_on"] = {k: v for k, v in fitted}
        return out

    def fitted_on_recording(self, fingerprint: str) -> str | None:
        """The set label under which this calibration was fitted on the recording of
        ``fingerprint``, or None (not fitted on it, or no ``fitted_on`` known)."""
        for label, fp in self.fitted_on:
            if fp == fingerprint:
                return label
        return None

    @classmethod
    def from_dict(cls, d: object, where: str = "calibration") -> "Calibration":
        if not isinstance(d, dict):
            raise CalibrationError(f"{where}: expected a mapping of calibration fields")
        known = {f for f in cls.__dataclass_fields__}
        unknown = sorted(str(k) for k in set(d) - known)
        if unknown:
            raise CalibrationError(
                f"{where}: unknown field(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})")
        required = ("accel_bias", "accel_scale", "gyro_bias", "gyro_scale")
        missing = [k for k in required if k not in d]
        if missing:
            raise CalibrationError(f"{where}: missing field(s) {', '.join(missing)}")
        try:
            return cls(**d)
        except CalibrationError as exc:
            raise CalibrationError(f"{where}: {exc}") from None
        except (TypeError, ValueError) as exc:
            raise CalibrationError(f"{where}: {exc}") from None

    def save(self, path: str | Path, header: str = "") -> None:
        """Write the YAML file; ``header``: more comment lines after the first two."""
        import yaml

        text = ("# ukf_orientation IMU calibration: bias in raw counts, signed scale in SI per\n"
                "# count (m/s² and rad/s), body axes x, y, z. See ukf_orientation.core.data.calibration.\n")
        text += "".join(f"# {ln}\n" if ln else "#\n" for ln in header.splitlines())
        text += yaml.safe_dump(self.to_dict(), sort_keys=False)
        from ..atomic import atomic_open

        with atomic_open(path, "w") as fh:
            fh.write(text)

    @classmethod
    def load(cls, path: str | Path) -> "Calibration":
        import yaml

        from ..yaml_numbers import safe_load

        path = Path(path)
        if not path.is_file():
            raise CalibrationError(f"{path}: no such calibration file")
        try:
            d = safe_load(path.read_text())
        except (yaml.YAMLError, UnicodeDecodeError) as exc:
            raise CalibrationError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
        cal = cls.from_dict(d, where=str(path))
        return cal if cal.source != "datasheet" else replace(cal, source=path.name)


def detect_rest(counts: NDArray[np.float64], ts: NDArray[np.float64], *,
                gyro_tol: float = 4.0, accel_tol: float = 4.0, window: float = 0.2,
                margin: float = 0.3) -> int:
    """Number of samples of the rest period at the start (0 if there is none).

    The rest ends at the first moment a short moving average of any gyro or accelerometer
    channel departs from the initial median by more than ``gyro_tol``/``accel_tol`` counts;
    ``margin`` seconds before that are dropped too.
    """
    c = np.asarray(counts, dtype=np.float64)
    t = np.asarray(ts, dtype=np.float64)
    n = c.shape[0]
    if n < 10:
        return 0
    dt = float(np.median(np.diff(t))) if n > 1 else 0.01
    w = max(1, int(round(window / max(dt, 1e-6))))
    head = c[: min(n, max(w * 2, int(round(0.5 / max(dt, 1e-6)))))]
    ref = np.median(head, axis=0)
    kernel = np.ones(w) / w
    smooth = np.stack([np.convolve(c[:, j], kernel, mode="valid") for j in range(6)], axis=1)
    tol = np.array([accel_tol] * 3 + [gyro_tol] * 3)
    moved = np.any(np.abs(smooth - ref) > tol, axis=1)
    end = int(np.argmax(moved)) if moved.any() else smooth.shape[0]
    end = max(0, end - int(round(margin / max(dt, 1e-6))))
    return end


#: Names of the raw ``vals`` rows (file order).
_ROW_NAMES = ("accel x", "accel y", "accel z", "gyro z", "gyro x", "gyro y")


def sensor_warnings(counts: NDArray[np.float64], frozen: NDArray[np.bool_] | None = None, *,
                    rail_fraction: float = 0.5, frozen_fraction: float = 0.5) -> list[str]:
    """What makes a recording's estimate meaningless although every sample is valid:
    a channel at the ADC's rail (0 or 1023 counts) in more than ``rail_fraction`` of the
    samples (saturated, or disconnected), a channel that never changes (a dead sensor gives
    a constant estimate), and the gyro flagged frozen — treated as missing — in more than
    ``frozen_fraction`` of the samples (a wrong ``gyro_freeze``/``gyro_freeze_tolerance``).
    One sentence each; empty when none applies."""
    c = np.asarray(counts, dtype=np.float64)
    out = []
    n = c.shape[0]
    if n < 2:
        return out
    for k, name in enumerate(_ROW_NAMES):
        col = c[:, k]
        rail = float(np.mean((col <= 0.0) | (col >= ADC_COUNTS)))
        if rail > rail_fraction:
            out.append(f"{name} reads the ADC's rail (0 or {ADC_COUNTS:g} counts) in "
                       f"{100 * rail:.0f}% of the samples: saturated or disconnected")
        elif np.ptp(col) == 0.0:
            out.append(f"{name} reads {col[0]:g} counts in every sample: a dead or "
                       f"disconnected sensor")
    if frozen is not None:
        f = float(np.mean(frozen))
        if f > frozen_fraction:
            out.append(f"the gyro matches the frozen-gyro signature in {100 * f:.0f}% of the "
                       f"samples and is ignored there (check gyro_freeze and "
                       f"gyro_freeze_tolerance of the calibration)")
    return out
