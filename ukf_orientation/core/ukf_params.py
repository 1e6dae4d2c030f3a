"""Tunables of the orientation UKF, with units, ranges and descriptions.

The table :data:`PARAMETER_SPECS` is the single source for the defaults, the ranges the
ROS node declares, and the README's parameter table.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

from .errors import UkfOrientationError

__all__ = ["FilterParams", "FilterParamError", "PARAMETER_SPECS", "N_STATE"]

#: Dimension of the error state: attitude (3), rate (3), gyro bias (3), gyro scale (3).
N_STATE = 12


class FilterParamError(UkfOrientationError):
    """A filter parameter is out of its range."""


# name: (default, min, max, unit, description)
PARAMETER_SPECS: dict[str, tuple[float, float, float, str, str]] = {
    "gravity": (9.80665, 9.0, 10.5, "m/s²", "magnitude of gravity"),
    "attitude_noise": (1.0e-4, 0.0, 1.0, "rad/√s",
                       "process noise of the attitude (random walk density)"),
    "rate_noise": (3.0, 1e-3, 1e3, "rad/s/√s",
                   "process noise of the angular velocity (angular-acceleration density)"),
    "bias_noise": (1.0e-5, 0.0, 1.0, "rad/s/√s", "random-walk density of the gyro bias"),
    "scale_noise": (1.0e-3, 0.0, 1.0, "1/√s", "random-walk density of the gyro scale error"),
    "gyro_noise": (0.005, 1e-5, 10.0, "rad/s", "gyro white-noise standard deviation per sample"),
    "accel_noise": (0.15, 1e-5, 10.0, "1 (unit vector)",
                    "accelerometer direction noise standard deviation at rest"),
    "accel_norm_tolerance": (0.08, 1e-4, 10.0, "1 (fraction of g)",
                             "departure of the accelerometer norm from g that doubles its variance"),
    "accel_rate_tolerance": (5.0, 1e-3, 1e3, "rad/s",
                             "rotation rate that doubles the accelerometer variance"),
    "rate_decay_time": (0.05, 1e-3, 1e3, "s",
                        "time constant with which ω decays to 0 while the gyro is missing"),
    "missing_gyro_rate_std": (5.0, 1e-3, 100.0, "rad/s",
                              "steady-state standard deviation of ω while the gyro is missing"),
    "max_heading_std": (0.1, 1e-4, 3.2, "rad",
                        "cap on the attitude standard deviation about the world vertical "
                        "(heading is unobservable; see ukf_reference.cap_heading)"),
    "initial_attitude_std": (0.05, 1e-6, 3.2, "rad", "initial attitude standard deviation"),
    "initial_rate_std": (0.05, 1e-6, 100.0, "rad/s", "initial angular-velocity standard deviation"),
    "initial_bias_std": (0.002, 1e-8, 1.0, "rad/s", "initial gyro-bias standard deviation"),
    "initial_scale_std": (0.05, 1e-8, 1.0, "1", "initial gyro-scale-error standard deviation"),
    "max_dt": (0.1, 1e-3, 10.0, "s",
               "longest step integrated as is; a longer gap is integrated as max_dt and the "
               "covariance inflated as for the whole gap"),
    "mean_iterations": (5, 1, 50, "1", "iterations of the gradient-descent quaternion mean"),
}


@dataclass(frozen=True)
class FilterParams:
    """Filter tunables; see :data:`PARAMETER_SPECS` for units and ranges."""

    gravity: float = PARAMETER_SPECS["gravity"][0]
    attitude_noise: float = PARAMETER_SPECS["attitude_noise"][0]
    rate_noise: float = PARAMETER_SPECS["rate_noise"][0]
    bias_noise: float = PARAMETER_SPECS["bias_noise"][0]
    scale_noise: float = PARAMETER_SPECS["scale_noise"][0]
    gyro_noise: float = PARAMETER_SPECS["gyro_noise"][0]
    accel_noise: float = PARAMETER_SPECS["accel_noise"][0]
    accel_norm_tolerance: float = PARAMETER_SPECS["accel_norm_tolerance"][0]
    accel_rate_tolerance: float = PARAMETER_SPECS["accel_rate_tolerance"][0]
    rate_decay_time: float = PARAMETER_SPECS["rate_decay_time"][0]
    missing_gyro_rate_std: float = PARAMETER_SPECS["missing_gyro_rate_std"][0]
    max_heading_std: float = PARAMETER_SPECS["max_heading_std"][0]
    initial_attitude_std: float = PARAMETER_SPECS["initial_attitude_std"][0]
    initial_rate_std: float = PARAMETER_SPECS["initial_rate_std"][0]
    initial_bias_std: float = PARAMETER_SPECS["initial_bias_std"][0]
    initial_scale_std: float = PARAMETER_SPECS["initial_scale_std"][0]
    max_dt: float = PARAMETER_SPECS["max_dt"][0]
    mean_iterations: int = int(PARAMETER_SPECS["mean_iterations"][0])

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            _, lo, hi, unit, _ = PARAMETER_SPECS[f.name]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (lo <= v <= hi):
                raise FilterParamError(
                    f"filter parameter '{f.name}' must be a number in [{lo:g}, {hi:g}] {unit}, "
                    f"got {v!r}")
        if float(self.mean_iterations) != int(self.mean_iterations):
            raise FilterParamError(
                f"filter parameter 'mean_iterations' must be a whole number, got "
                f"{self.mean_iterations!r}")
        object.__setattr__(self, "mean_iterations", int(self.mean_iterations))

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def markdown_table() -> str:
    """The README's filter-parameter table (a test keeps the README equal to it)."""
    rows = ["| parameter | default | range | unit | meaning |", "|---|---|---|---|---|"]
    for name, (default, lo, hi, unit, text) in PARAMETER_SPECS.items():
        rows.append(f"| `{name}` | {default:g} | [{lo:g}, {hi:g}] | {unit} | {text} |")
    return "\n".join(rows)
