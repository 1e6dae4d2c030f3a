"""Tunables of the orientation UKF, with units, ranges and descriptions.

The table :data:`PARAMETER_SPECS` is the single source for the defaults, the ranges the
ROS node declares, and the parameter table in the documentation.

Every noise figure is a continuous-time quantity (a density or a time constant), so the
same values mean the same filter at 50 Hz and at 1 kHz. The defaults describe a generic
calibrated MEMS IMU in SI units (gyro bias not necessarily removed); sensor profiles
(``config/<name>.yaml``, see :mod:`ukf_orientation.core.filter.profiles`) override them for a
particular board, e.g. the ESE650 rig.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, make_dataclass

from ..errors import UkfOrientationError

__all__ = ["FilterParams", "FilterParamError", "PARAMETER_SPECS", "MAG_PARAMETERS",
           "CAMERA_PARAMETERS", "N_STATE",
           "STATE_LAYOUT", "markdown_table"]

#: Dimension of the error state: attitude (3), gyro bias (3), gyro scale error (3),
#: velocity (3), accelerometer bias (3).
N_STATE = 15
#: Error-state blocks: name → (first index, unit).
STATE_LAYOUT = {
    "attitude": (0, "rad, rotation vector on the body side"),
    "gyro_bias": (3, "rad/s"),
    "gyro_scale": (6, "1 (ω = (1 − s)∘(gyro − b))"),
    "velocity": (9, "m/s, world frame"),
    "accel_bias": (12, "m/s², body frame"),
}


class FilterParamError(UkfOrientationError):
    """A filter parameter is out of its range."""


# name: (default, min, max, unit, description)
PARAMETER_SPECS: dict[str, tuple[float, float, float, str, str]] = {
    "gravity": (9.80665, 9.0, 10.5, "m/s²", "magnitude of gravity"),
    # --- sensor noise (continuous time)
    "gyro_noise_density": (0.0002, 1e-7, 1.0, "rad/s/√Hz",
                           "gyro white-noise density (angle random walk); the per-sample "
                           "standard deviation is this / √dt"),
    "accel_noise_density": (0.005, 1e-6, 10.0, "m/s²/√Hz",
                            "accelerometer white-noise density (velocity random walk)"),
    "gyro_bias_walk": (2e-04, 0.0, 0.1, "rad/s/√s",
                       "random-walk density of the gyro bias (2e-4: a MEMS gyro whose bias "
                       "follows its temperature, σ ≈ 0.3 °/s after 10 min; a bias held "
                       "constant in a lab gains a little from less)"),
    "gyro_scale_walk": (0.0, 0.0, 0.1, "1/√s",
                        "random-walk density of the gyro scale error"),
    "accel_bias_walk": (0.001, 0.0, 1.0, "m/s²/√s",
                        "random-walk density of the accelerometer bias"),
    # --- motion: the accelerometer's gravity information
    "velocity_std": (0.2, 1e-3, 100.0, "m/s",
                     "typical speed of the body: the integrated accelerometer (velocity in "
                     "the world frame) is held near zero with this spread, which turns the "
                     "accelerometer into a tilt reference that linear, centripetal and "
                     "vibration accelerations average out of"),
    "velocity_time": (0.5, 1e-2, 100.0, "s",
                      "correlation time of the body's velocity (with velocity_std: the "
                      "pseudo-measurement density 2·velocity_std²·velocity_time)"),
    "velocity_decay_time": (5.0, 0.1, 1e6, "s",
                            "time constant with which the velocity state forgets: a constant "
                            "velocity (a vehicle cruising) held longer than this is not read "
                            "as a tilt"),
    "gyro_rate_noise": (0.001, 0.0, 0.1, "1/√Hz",
                        "attitude noise per rad/s of rotation rate: the white part of the "
                        "gyro's residual scale, axis-misalignment and non-linearity errors "
                        "(the attitude noise density is √(gyro_noise_density² + "
                        "(gyro_rate_noise·|ω|)²))"),
    "accel_timing": (0.5, 0.0, 1.0, "1 (fraction of dt)",
                     "where in the sample interval an accelerometer reading belongs: 0.5 its "
                     "middle (a sensor that averages over the interval), 1 the stamp itself "
                     "(a point sample); the reading is rotated into the world with the "
                     "attitude there"),
    "velocity_adapt_time": (2.0, 0.0, 1e3, "s",
                            "time constant of the running mean square of the estimated "
                            "velocity on each world axis: the velocity spread on that axis "
                            "follows it wherever it exceeds velocity_std (a body that moves "
                            "faster, or a vehicle along its path, is held less tightly near "
                            "zero velocity); 0: a fixed spread of velocity_std"),
    "velocity_persistent_max": (1.0, 0.0, 1e3, "m/s",
                                "largest persistent velocity (on each world axis, the running "
                                "mean of the estimated velocity over velocity_adapt_time) that "
                                "widens the velocity spread; beyond it only the velocity's "
                                "variation does: a velocity held in one direction is what a "
                                "tilt error builds (g·sin ε·velocity_decay_time, 1 m/s for "
                                "1.2°), and a spread widened for it weakens the correction of "
                                "that error (a filter started in a moving vehicle, a gyro bias "
                                "that jumps); 1000: any velocity widens it"),
    "lever_arm": (0.0, 0.0, 10.0, "m",
                  "typical distance of the IMU from the body's centre of rotation: its velocity "
                  "ω×r (rotation with a lever arm) widens the velocity spread to "
                  "√(velocity_std² + (|ω|·lever_arm)²)"),
    "gravity_direction_noise": (0.0, 0.0, 10.0, "rad/√Hz",
                                "density of a direct gravity-direction update from each "
                                "accelerometer sample (fast tilt correction for gyros with "
                                "large errors); 0: off"),
    "accel_norm_tolerance": (0.1, 1e-3, 10.0, "1 (fraction of g)",
                             "departure of |accel| from g that doubles the variance of the "
                             "direct gravity-direction update"),
    "accel_rate_tolerance": (3.0, 1e-3, 1e3, "rad/s",
                             "rotation rate that doubles the variance of the direct "
                             "gravity-direction update"),
    # --- prior uncertainty and bounds
    "initial_tilt_std": (0.05, 1e-6, 3.2, "rad",
                         "standard deviation of the tilt taken from the first accelerometer "
                         "sample (heading starts at 0 with no uncertainty: it is relative)"),
    "initial_gyro_bias_std": (0.03, 1e-8, 1.0, "rad/s",
                              "gyro bias standard deviation before any rest or motion "
                              "(0.03 rad/s ≈ 1.7 °/s: a bias that was never removed)"),
    "gyro_scale_std": (0.012, 1e-8, 0.5, "1",
                       "prior standard deviation of the gyro scale error per axis"),
    "max_gyro_scale_error": (0.15, 1e-6, 0.5, "1",
                             "bound on the estimated gyro scale error per axis"),
    "initial_accel_bias_std": (0.05, 1e-8, 10.0, "m/s²",
                               "prior standard deviation of the accelerometer bias per axis"),
    "max_accel_bias": (1.0, 1e-6, 10.0, "m/s²",
                       "bound on the estimated accelerometer bias per axis"),
    "max_heading_std": (0.7, 1e-4, 1.5, "rad",
                        "cap on the internal heading spread of the sigma points (heading is "
                        "unobservable; the published covariance keeps growing honestly)"),
    # --- missing gyro samples (e.g. the ESE650's frozen gyro)
    "missing_gyro_noise": (0.3, 1e-6, 100.0, "rad/√s",
                           "attitude random-walk density while the gyro is missing"),
    "missing_gyro_decay_time": (0.05, 1e-3, 1e3, "s",
                                "time constant with which the last rate decays to 0 while "
                                "the gyro is missing"),
    # --- rest detection (zero-rate and zero-velocity updates)
    "rest_min_time": (1.0, 0.0, 1e3, "s", "stillness needed before the body counts as at rest; "
                      "0: no rest detection"),
    "rest_gyro_threshold": (0.002, 0.0, 1.0, "rad/s",
                            "rotation rate (bias removed) below which the body may be at rest, "
                            "on top of the gyro noise and the bias uncertainty"),
    "rest_accel_threshold": (0.5, 0.0, 100.0, "m/s²",
                             "change of the specific force below which the body may be at "
                             "rest, on top of the accelerometer noise"),
    "rest_detect_time": (0.05, 1e-3, 10.0, "s",
                         "averaging time of the rest detector's rate and acceleration"),
    "rest_average_time": (0.5, 1e-3, 100.0, "s",
                          "averaging time of the gyro reading used as the bias at rest"),
    "rest_rate_noise": (0.002, 0.0, 1.0, "rad/s",
                        "residual rotation allowed at rest (limits how fast a rest teaches "
                        "the bias)"),
    "rest_velocity_std": (0.01, 1e-6, 10.0, "m/s", "velocity spread at rest (zero-velocity "
                          "update)"),
    # --- magnetometer (used only when magnetometer samples are given; see
    # :mod:`ukf_orientation.core.filter.magnetometer`)
    "mag_heading_noise": (0.1, 1e-4, 10.0, "rad/√Hz",
                          "density of the magnetometer's heading error: the white-noise "
                          "equivalent of an indoor field whose direction varies by ~3.3° "
                          "RMS along the path, correlated over ~1.5 s (0.058 rad·√(2·1.5 "
                          "s)); the per-sample variance is this² / the sample period"),
    "mag_norm_tolerance": (0.08, 1e-3, 10.0, "1 (fraction of the field)",
                           "departure of the field's norm from the learnt one that doubles "
                           "the heading variance; beyond 3× (with the dip and the "
                           "innovation: a combined deviation of 3) the sample is rejected"),
    "mag_dip_tolerance": (0.05, 1e-3, 1.6, "rad",
                          "departure of the field's dip from the learnt one that doubles the "
                          "heading variance; beyond 3× the sample is rejected"),
    "mag_innovation_tolerance": (3.0, 0.1, 100.0, "1 (standard deviations)",
                                 "departure of the field's heading, averaged over 1.5 s, from "
                                 "the filter's, in its predicted standard deviations, that "
                                 "doubles the heading variance (a disturbance that turns the "
                                 "field without changing its norm or dip)"),
    "mag_disturbance_time": (5.0, 0.01, 1e4, "s",
                             "memory of recent disturbances: the heading variance is also "
                             "multiplied by 1 + the combined deviation² averaged over about "
                             "this time, so a field that was just disturbed is trusted less"),
    "mag_learn_time": (1.0, 0.0, 100.0, "s",
                       "averaging time of the reference field (norm and dip) learnt from the "
                       "first samples, or after a relearn; its samples are not checked"),
    "mag_reference_time": (30.0, 1.0, 1e5, "s",
                           "time constant with which the learnt norm and dip follow the "
                           "samples used (a field that changes slowly, or from place to "
                           "place)"),
    "mag_relearn_time": (20.0, 1.0, 1e5, "s",
                         "continuous rejection after which the field is taken to have "
                         "changed for good (a new place): norm and dip are learnt anew"),
    "mag_max_heading_rate": (0.2, 1e-3, 100.0, "rad/s",
                             "fastest heading correction the magnetometer may make: a "
                             "heading re-acquired after a disturbance turns back smoothly"),
    "mag_max_age": (0.1, 1e-4, 10.0, "s",
                    "largest time between a magnetometer sample and the filter's last IMU "
                    "sample for it to be used (rotated by the rate over that time)"),
    "initial_mag_heading_std": (0.1, 1e-4, 3.2, "rad",
                                "standard deviation of the heading taken from the first "
                                "magnetometer sample"),
    "mag_bias_time": (60.0, 1.0, 1e5, "s",
                      "memory (time constant) of the hard-iron sphere fit's statistics"),
    "mag_bias_min_spread": (0.15, 0.0, 0.58, "1 (fraction of the field)",
                            "smallest standard deviation of the field samples along any "
                            "axis, relative to the field's norm, for the hard-iron fit to be "
                            "used (a sphere covered evenly gives 0.58, hand-held motion "
                            "0.2–0.35 over 20 s; a turn about one axis 0 along it: not "
                            "observable); 0: never use it"),
    "mag_bias_max_residual": (0.03, 1e-4, 1.0, "1 (fraction of the field)",
                              "largest RMS misfit of the hard-iron sphere, relative to its "
                              "radius, for the fit to be used (soft iron and disturbances "
                              "make it larger); a new offset must also halve the misfit of "
                              "the one in use"),
    "max_mag_bias": (1e-3, 0.0, 0.01, "T",
                     "bound on the hard-iron (magnetometer bias) estimate"),
    # --- camera (used only when registered camera rotations are given; see
    # :mod:`ukf_orientation.core.filter.camera`)
    "camera_noise": (0.002, 1e-5, 1.0, "rad",
                     "standard deviation per axis of a registered frame's rotation (the "
                     "stitcher's registration to its panorama: about half a camera pixel, "
                     "0.1° for a 320-pixel 60° frame)"),
    "camera_gate": (5.0, 1.0, 1e3, "1 (standard deviations)",
                    "Mahalanobis distance of a registered rotation from the filter's, in its "
                    "predicted standard deviations, beyond which the frame is rejected "
                    "(counted)"),
    "camera_max_delay": (2.0, 0.0, 60.0, "s",
                         "history kept for late camera rotations: one stamped up to this "
                         "long before the newest IMU sample is applied at its own stamp and "
                         "the IMU samples since are filtered again; an older one is counted "
                         "as too old"),
    "camera_map_tilt_noise": (0.05, 1e-4, 1.0, "rad",
                              "tilt error of one accelerometer sample as a reading of the "
                              "panorama's up (linear and centripetal acceleration of "
                              "hand-held motion): the panorama frame's tilt is the weighted "
                              "mean over the registered frames"),
    "camera_map_tilt_floor": (0.005, 0.0, 0.2, "rad",
                              "prior standard deviation per axis of the accelerometer's "
                              "body-fixed error of direction (its calibration: a board "
                              "calibrated level at rest while resting tilted; axis "
                              "misalignment), learnt with the panorama's up as the body "
                              "turns; what is left of it is shared by every frame and the "
                              "published covariance carries it; 0: the accelerometer's up "
                              "taken as it is"),
    "camera_extrinsic_std": (0.035, 0.0, 0.5, "rad",
                             "prior standard deviation per axis of the error of the "
                             "camera-IMU rotation the stitcher assumes (its camera_rpy), "
                             "learnt from the rotations the gyro and the camera see between "
                             "frames; 0: not learnt"),
    "camera_time_offset": (0.0, -1.0, 1.0, "s",
                           "camera clock minus IMU clock, as known: a frame stamped t was "
                           "taken at IMU time t - camera_time_offset (the prior of the "
                           "offset the filter learns)"),
    "camera_time_offset_std": (0.05, 0.0, 1.0, "s",
                               "prior standard deviation of that offset, learnt from how the "
                               "registered rotations lag or lead the gyro while the body "
                               "turns (an unsynchronised camera clock, a transport delay "
                               "in the stamps); 0: not learnt"),
    "camera_time_noise": (0.003, 0.0, 1.0, "s",
                          "jitter of a frame's stamp (exposure, trigger, driver): the "
                          "measurement's variance grows by (rate · jitter)² along the "
                          "rotation axis"),
    # --- numerics and streams
    "max_dt": (0.1, 1e-3, 10.0, "s",
               "longest step integrated as is; a longer gap is integrated as max_dt and the "
               "covariance inflated as for the whole gap"),
    "mean_iterations": (5, 1, 50, "1", "iterations of the gradient-descent quaternion mean"),
}

_INTEGER = {"mean_iterations"}

#: The parameters that act only on magnetometer samples (a 6-axis run ignores them).
MAG_PARAMETERS = tuple(n for n in PARAMETER_SPECS if n.startswith("mag_")
                       or n in ("initial_mag_heading_std", "max_mag_bias"))

#: The parameters that act only on camera rotations (a run without a camera ignores them).
CAMERA_PARAMETERS = tuple(n for n in PARAMETER_SPECS if n.startswith("camera_"))


def _cls():
    spec = [(name, int if name in _INTEGER else float, PARAMETER_SPECS[name][0])
            for name in PARAMETER_SPECS]
    return make_dataclass("_FilterParamsBase", spec, frozen=True)


@dataclass(frozen=True)
class FilterParams(_cls()):
    """Filter tunables; see :data:`PARAMETER_SPECS` for units, ranges and meanings."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            _, lo, hi, unit, _ = PARAMETER_SPECS[f.name]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (lo <= v <= hi):
                raise FilterParamError(
                    f"filter parameter '{f.name}' must be a number in [{lo:g}, {hi:g}] {unit}, "
                    f"got {v!r}")
        for name in _INTEGER:
            v = getattr(self, name)
            if float(v) != int(v):
                raise FilterParamError(
                    f"filter parameter '{name}' must be a whole number, got {v!r}")
            object.__setattr__(self, name, int(v))
        if self.max_gyro_scale_error < self.gyro_scale_std:
            raise FilterParamError(
                f"max_gyro_scale_error ({self.max_gyro_scale_error:g}) must be at least "
                f"gyro_scale_std ({self.gyro_scale_std:g})")

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def markdown_table() -> str:
    """The documentation's filter-parameter table (a test keeps the docs equal to it)."""
    rows = ["| parameter | default | range | unit | meaning |", "|---|---|---|---|---|"]
    for name, (default, lo, hi, unit, text) in PARAMETER_SPECS.items():
        rows.append(f"| `{name}` | {default:g} | [{lo:g}, {hi:g}] | {unit} | {text} |")
    return "\n".join(rows)
