"""Simulated 6-axis IMUs in SI units: what a ROS driver would publish.

Pure core (numpy only). A :class:`SensorSpec` describes one IMU model with datasheet-style
numbers; :func:`sample_imu` turns a :class:`~.simulate.Trajectory` into a recording
(:class:`SiRecording`) of that sensor at a given rate, with its truth.

Sensor model, per axis of the body frame (x forward, y left, z up)::

    gyro  = (I + diag(s_g) + M_g) ω̄ + b_g(t) + n_g        rad/s
    accel = (I + diag(s_a) + M_a) f̄ + b_a(t) + n_a        m/s²  (specific force, +g up at rest)

* ``ω̄``, ``f̄``: the true body rate and the specific force at the IMU (mounted
  ``lever_arm`` metres from the rotation centre, so centripetal and tangential
  acceleration are in it) **averaged over the sample interval**, as a sensor with an
  integrating decimation filter reports them;
* ``s``: per-axis scale errors drawn once per recording, N(0, ``*_scale_std``²);
* ``M``: cross-axis sensitivity (the sensing axes out of square and the chip turned on the
  board), the off-diagonal elements drawn once, N(0, ``*_misalignment_std``²), zero on the
  diagonal: what a real unit keeps after a per-axis calibration (a few 0.1 % on a
  calibrated part, ~1–2 % on a consumer one);
* ``b(t)``: a bias drawn once, N(0, ``*_bias_std``²), plus a random walk of density
  ``*_bias_walk``, plus bias instability: a first-order Gauss–Markov process of standard
  deviation ``*_bias_instability`` and correlation time ``bias_correlation_time`` (what
  the flat part of an Allan deviation shows);
* ``n``: white noise of density ``*_noise_density`` (per-sample σ = density / √dt);
* then quantisation to ``*_resolution`` and clipping to ``±*_range``.

Sample times are ``1 / rate`` apart with a jitter of ``jitter`` (fraction of the period);
the stamps are the true sample times. Units: noise densities in rad/s/√Hz and
m/s²/√Hz, bias walks in rad/s/√s and m/s²/√s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from .. import quaternion as quat
from ..data.calibration import GRAVITY
from ..errors import UkfOrientationError
from .simulate import Trajectory

__all__ = ["SensorError", "SensorSpec", "SiRecording", "SENSORS", "sample_imu", "sensor",
           "filter_params_for", "gyro_bias_drift"]


class SensorError(UkfOrientationError):
    """An unknown sensor model or a bad sensor parameter."""


@dataclass(frozen=True)
class SensorSpec:
    """One IMU model (see the module text for the meaning of each number)."""

    name: str
    description: str
    rate_hz: float                       # the model's usual output rate (Hz)
    gyro_noise_density: float            # rad/s/√Hz
    gyro_bias_std: float                 # rad/s
    gyro_bias_walk: float                # rad/s/√s
    gyro_scale_std: float                # 1
    gyro_range: float                    # rad/s
    gyro_resolution: float               # rad/s (0: none)
    accel_noise_density: float           # m/s²/√Hz
    accel_bias_std: float                # m/s²
    accel_bias_walk: float               # m/s²/√s
    accel_scale_std: float               # 1
    accel_range: float                   # m/s²
    accel_resolution: float              # m/s² (0: none)
    lever_arm: tuple[float, float, float] = (0.03, 0.01, 0.02)   # m, body axes
    jitter: float = 0.01                 # stamp jitter, fraction of the period
    #: fixed per-axis scale errors on top of the random ones (the ESE650 board's)
    gyro_scale_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_misalignment_std: float = 0.0        # 1 (rad), per off-diagonal element
    accel_misalignment_std: float = 0.0       # 1 (rad), per off-diagonal element
    gyro_bias_instability: float = 0.0        # rad/s, Gauss–Markov standard deviation
    accel_bias_instability: float = 0.0       # m/s², Gauss–Markov standard deviation
    bias_correlation_time: float = 100.0      # s, of both Gauss–Markov bias processes

    def __post_init__(self) -> None:
        for f in ("rate_hz", "gyro_range", "accel_range"):
            v = getattr(self, f)
            if not (math.isfinite(v) and v > 0):
                raise SensorError(f"sensor '{self.name}': {f} must be > 0, got {v!r}")
        for f in ("gyro_noise_density", "gyro_bias_std", "gyro_bias_walk", "gyro_scale_std",
                  "gyro_resolution", "accel_noise_density", "accel_bias_std",
                  "accel_bias_walk", "accel_scale_std", "accel_resolution", "jitter",
                  "gyro_misalignment_std", "accel_misalignment_std",
                  "gyro_bias_instability", "accel_bias_instability"):
            v = getattr(self, f)
            if not (math.isfinite(v) and v >= 0):
                raise SensorError(f"sensor '{self.name}': {f} must be >= 0, got {v!r}")
        v = self.bias_correlation_time
        if not (math.isfinite(v) and v > 0):
            raise SensorError(f"sensor '{self.name}': bias_correlation_time must be > 0, "
                              f"got {v!r}")

    def at_rate(self, rate_hz: float) -> "SensorSpec":
        """The same sensor configured for another output rate (Hz)."""
        return replace(self, rate_hz=float(rate_hz))


_DPS = math.pi / 180.0
_MG = GRAVITY / 1000.0

#: The models the benchmark uses, by name.
SENSORS: dict[str, SensorSpec] = {
    # A consumer MEMS part (MPU-6050 / BMI160 class) as many ROS drivers publish it:
    # factory trim only, the gyro bias not removed (±1 °/s), 16-bit outputs.
    "consumer": SensorSpec(
        "consumer", "consumer MEMS, gyro bias not removed (σ 0.5 °/s)", 100.0,
        gyro_noise_density=0.008 * _DPS, gyro_bias_std=0.5 * _DPS,
        gyro_bias_walk=2e-5, gyro_scale_std=0.015, gyro_range=2000 * _DPS,
        gyro_resolution=2000 * _DPS / 32768, accel_noise_density=150e-6 * GRAVITY,
        accel_bias_std=4 * _MG, accel_bias_walk=1e-4, accel_scale_std=0.005,
        accel_range=16 * GRAVITY, accel_resolution=16 * GRAVITY / 32768,
        lever_arm=(0.04, 0.01, 0.02), jitter=0.02,
        gyro_misalignment_std=0.01, accel_misalignment_std=0.005,
        gyro_bias_instability=1e-4, accel_bias_instability=2e-3),
    # A calibrated industrial MEMS unit (Xsens / BMI088 class), biases calibrated.
    "calibrated": SensorSpec(
        "calibrated", "calibrated industrial MEMS (bias σ 0.1 °/s, scale σ 0.3 %)", 286.0,
        gyro_noise_density=0.005 * _DPS, gyro_bias_std=0.1 * _DPS, gyro_bias_walk=1e-5,
        gyro_scale_std=0.003, gyro_range=2000 * _DPS, gyro_resolution=0.0,
        accel_noise_density=80e-6 * GRAVITY, accel_bias_std=2 * _MG, accel_bias_walk=5e-5,
        accel_scale_std=0.002, accel_range=16 * GRAVITY, accel_resolution=0.0,
        lever_arm=(0.03, 0.0, 0.02), jitter=0.005,
        gyro_misalignment_std=0.002, accel_misalignment_std=0.002,
        gyro_bias_instability=5e-5, accel_bias_instability=1.5e-3),
    # The ESE650 board in SI units: 10-bit counts (≈1 °/s and 0.1 m/s² steps), the
    # datasheet sensitivities off by −8 / −5 / +3.5 %, biases removed at rest.
    "ese650": SensorSpec(
        "ese650", "ESE650-like 10-bit board, gyro scales off by −8/−5/+3.5 %", 100.0,
        gyro_noise_density=9.3e-4, gyro_bias_std=0.1 * _DPS, gyro_bias_walk=1e-4,
        gyro_scale_std=0.003, gyro_range=8.6, gyro_resolution=0.9687 * _DPS,
        accel_noise_density=2.9e-3, accel_bias_std=0.1, accel_bias_walk=3e-4,
        accel_scale_std=0.01, accel_range=3.3 * GRAVITY, accel_resolution=GRAVITY / 102.3,
        lever_arm=(0.05, 0.0, 0.03), jitter=0.05, gyro_scale_offset=(-0.082, -0.052, 0.035),
        gyro_misalignment_std=0.01, accel_misalignment_std=0.01,
        gyro_bias_instability=2e-4, accel_bias_instability=5e-3),
    # BROAD's myon aktos-t (a factory-calibrated 16-bit unit at 285.7 Hz), from
    # benchmarks/real_vs_sim.py on its 12 trials: white noise over the quiet stretches of
    # the initial rests (gyro 0.87–1.05e-4 rad/s/√Hz; accelerometer 2.5 / 2.7 / 4.1e-3
    # m/s²/√Hz on x / y / z, one density here: their RMS), the flat part of the Allan
    # deviation as bias instability, the rest biases (gyro 0.02–0.5 °/s per axis, RMS 0.23;
    # accelerometer 0.004–0.07 m/s²), scale and cross-axis 0.1–0.3 % (gyro against the
    # optical truth), its ±2000 °/s and ±16 g ranges and output steps (0.061 °/s, 0.4 mg).
    # The samples are evenly spaced (t = k / fs): no stamp jitter.
    "aktos": SensorSpec(
        "aktos", "BROAD's myon aktos-t (calibrated, bias σ 0.25 °/s, scale σ 0.2 %)", 285.714,
        gyro_noise_density=1.0e-4, gyro_bias_std=0.25 * _DPS, gyro_bias_walk=2e-5,
        gyro_scale_std=0.002, gyro_range=2000 * _DPS, gyro_resolution=2000 * _DPS / 32768,
        accel_noise_density=3.2e-3, accel_bias_std=0.03, accel_bias_walk=5e-5,
        accel_scale_std=0.003, accel_range=16 * GRAVITY, accel_resolution=0.4 * _MG,
        lever_arm=(0.03, 0.0, 0.02), jitter=0.0,
        gyro_misalignment_std=0.002, accel_misalignment_std=0.002,
        gyro_bias_instability=8e-5, accel_bias_instability=2e-3),
    # A tactical-grade unit (ADIS16495 / STIM300 class).
    "tactical": SensorSpec(
        "tactical", "tactical grade (ARW 0.15 °/√h, bias 10 °/h)", 1000.0,
        gyro_noise_density=4.4e-5, gyro_bias_std=10.0 / 3600 * _DPS, gyro_bias_walk=1e-6,
        gyro_scale_std=0.0005, gyro_range=2000 * _DPS, gyro_resolution=0.0,
        accel_noise_density=20e-6 * GRAVITY, accel_bias_std=0.5 * _MG, accel_bias_walk=1e-5,
        accel_scale_std=0.0005, accel_range=40 * GRAVITY, accel_resolution=0.0,
        lever_arm=(0.03, 0.0, 0.02), jitter=0.001,
        gyro_misalignment_std=0.0005, accel_misalignment_std=0.0005,
        gyro_bias_instability=5e-6, accel_bias_instability=1e-4),
}


def sensor(name: str, rate_hz: float | None = None) -> SensorSpec:
    """The model ``name`` of :data:`SENSORS`, at ``rate_hz`` (default: its own rate)."""
    if name not in SENSORS:
        raise SensorError(f"unknown sensor {name!r}; choose from {', '.join(SENSORS)}")
    spec = SENSORS[name]
    return spec if rate_hz is None else spec.at_rate(rate_hz)


@dataclass
class SiRecording:
    """A simulated SI recording and its truth at the sample stamps (seconds from 0)."""

    ts: NDArray[np.float64]                # (N,)
    accel: NDArray[np.float64]             # (N, 3) m/s²
    gyro: NDArray[np.float64]              # (N, 3) rad/s
    orientation: NDArray[np.float64]       # (N, 4) true body→world, scalar-first
    spec: SensorSpec
    gyro_bias: NDArray[np.float64] = field(repr=False, default=None)      # (N, 3)
    accel_bias: NDArray[np.float64] = field(repr=False, default=None)     # (N, 3)
    gyro_scale: NDArray[np.float64] = field(repr=False, default=None)     # (3,) s_g
    accel_scale: NDArray[np.float64] = field(repr=False, default=None)    # (3,) s_a
    rate_true: NDArray[np.float64] = field(repr=False, default=None)      # (N, 3) ω̄
    force_true: NDArray[np.float64] = field(repr=False, default=None)     # (N, 3) f̄
    description: str = ""

    def __len__(self) -> int:
        return int(self.ts.size)


def _stamps(duration: float, rate_hz: float, jitter: float, rng: np.random.Generator) -> NDArray:
    period = 1.0 / rate_hz
    n = int(math.floor(duration * rate_hz)) + 1
    t = period * np.arange(n)
    if jitter > 0:
        t = t + np.clip(rng.normal(0.0, jitter * period, n), -0.4 * period, 0.4 * period)
        t[0] = 0.0
    return t[t <= duration]


def _interval_mean(t_fine: NDArray, y_fine: NDArray, ts: NDArray) -> NDArray:
    """Mean of ``y`` over ``[ts[k-1], ts[k]]`` (trapezoid on the fine grid; for k = 0 the
    interval one period before the first stamp)."""
    c = np.concatenate([np.zeros((1,) + y_fine.shape[1:]),
                        np.cumsum(0.5 * (y_fine[1:] + y_fine[:-1])
                                  * np.diff(t_fine)[:, None], axis=0)])
    period = ts[1] - ts[0] if ts.size > 1 else 0.01
    edges = np.concatenate([[ts[0] - period], ts])
    ci = np.stack([np.interp(edges, t_fine, c[:, j]) for j in range(c.shape[1])], -1)
    return np.diff(ci, axis=0) / np.diff(edges)[:, None]


def _ar1(phi: NDArray, e: NDArray) -> NDArray:
    """``x[k] = phi[k] x[k-1] + e[k]`` (x[0] = e[0]) for (N, 3) innovations, by blocks of
    exact products so that no Python loop runs per sample."""
    x = np.empty_like(e)
    x[0] = e[0]
    # blocks short enough that the products of phi stay far from underflow
    decay = float(np.max(-np.log(np.clip(phi, 1e-300, 1.0)), initial=0.0))
    block = int(max(1, min(256, 200.0 / decay if decay > 0 else 256)))
    for k0 in range(1, e.shape[0], block):
        k1 = min(k0 + block, e.shape[0])
        c = np.cumprod(phi[k0:k1])                         # phi products from k0
        # x[k] = c_k x[k0-1] + Σ_{j ≤ k} (c_k / c_j) e[j]
        x[k0:k1] = c[:, None] * (x[k0 - 1] + np.cumsum(e[k0:k1] / c[:, None], axis=0))
    return x


def sample_imu(trajectory: Trajectory, spec: SensorSpec, seed: int = 0, *,
               gravity: float = GRAVITY) -> SiRecording:
    """Record ``trajectory`` with the IMU ``spec`` at ``spec.rate_hz`` (see the module text).

    ``gravity`` (m/s², along world −z) is the local gravity of the simulated place: the
    standard 9.80665 unless a replayed recording was made where it differs (Berlin's
    9.8128 for BROAD)."""
    if not (math.isfinite(gravity) and gravity > 0):
        raise SensorError(f"gravity must be > 0 m/s², got {gravity!r}")
    # Separate streams: the sensor's constants (bias, scale) do not depend on the rate, so
    # one seed is the same sensor at 100 Hz and at 1 kHz.
    r_const, r_stamp, r_walk, r_noise, r_gm = (
        np.random.default_rng(s) for s in np.random.SeedSequence([int(seed), 7919]).spawn(5))
    duration = trajectory.duration
    ts = _stamps(duration, spec.rate_hz, spec.jitter, r_stamp)
    n = ts.size
    # fine grid: ≥ 8 sub-samples per period and ≥ 4 kHz (vibration, taps)
    fs = max(4000.0, 8.0 * spec.rate_hz)
    t0 = -2.0 / spec.rate_hz
    tf = np.linspace(t0, duration, int(math.ceil((duration - t0) * fs)) + 1)
    h = tf[1] - tf[0]
    qf = trajectory.orientation(tf)
    # body rate on the fine grid: mean over each sub-interval, placed at its middle
    w_mid = quat.to_rotvec(quat.multiply(quat.conjugate(qf[:-1]), qf[1:])) / h
    w_f = np.empty((tf.size, 3))
    w_f[1:-1] = 0.5 * (w_mid[1:] + w_mid[:-1])
    w_f[0], w_f[-1] = w_mid[0], w_mid[-1]
    # specific force at the IMU: Rᵀ (p̈ + g ẑ), p the IMU's position (lever arm)
    r = np.asarray(spec.lever_arm, dtype=np.float64)
    p = trajectory.position(tf) + quat.rotate(qf, r)
    acc = np.empty_like(p)
    acc[1:-1] = (p[2:] - 2.0 * p[1:-1] + p[:-2]) / (h * h)
    acc[0], acc[-1] = acc[1], acc[-2]
    acc[:, 2] += gravity
    f_f = quat.rotate_inverse(qf, acc)
    w_bar = _interval_mean(tf, w_f, ts)
    f_bar = _interval_mean(tf, f_f, ts)

    dt = np.diff(ts, prepend=ts[0] - 1.0 / spec.rate_hz)

    u = r_const.normal(0.0, 1.0, (4, 3))
    s_g = u[0] * spec.gyro_scale_std + np.asarray(spec.gyro_scale_offset)
    s_a = u[1] * spec.accel_scale_std

    # drawn after the scales and biases, so a sensor without cross-axis terms gives the
    # same recording as before they existed
    off = 1.0 - np.eye(3)
    m_g = r_const.normal(0.0, 1.0, (3, 3)) * off * spec.gyro_misalignment_std
    m_a = r_const.normal(0.0, 1.0, (3, 3)) * off * spec.accel_misalignment_std

    def bias(b0, walk):
        steps = r_walk.normal(0.0, 1.0, (n, 3)) * (walk * np.sqrt(dt))[:, None]
        steps[0] = 0.0
        return b0 + np.cumsum(steps, axis=0)

    def instability(sigma):
        if sigma <= 0.0:
            return 0.0
        phi = np.exp(-dt / spec.bias_correlation_time)
        e = r_gm.normal(0.0, 1.0, (n, 3)) * (sigma * np.sqrt(1.0 - phi * phi))[:, None]
        e[0] = r_gm.normal(0.0, sigma, 3)
        return _ar1(phi, e)

    b_g = bias(u[2] * spec.gyro_bias_std, spec.gyro_bias_walk) \
        + instability(spec.gyro_bias_instability)
    b_a = bias(u[3] * spec.accel_bias_std, spec.accel_bias_walk) \
        + instability(spec.accel_bias_instability)
    sd_g = spec.gyro_noise_density / np.sqrt(dt)
    sd_a = spec.accel_noise_density / np.sqrt(dt)
    gyro = (1.0 + s_g) * w_bar + w_bar @ m_g.T + b_g \
        + r_noise.normal(0.0, 1.0, (n, 3)) * sd_g[:, None]
    accel = (1.0 + s_a) * f_bar + f_bar @ m_a.T + b_a \
        + r_noise.normal(0.0, 1.0, (n, 3)) * sd_a[:, None]

    def digitise(x, res, rng_):
        if res > 0:
            x = np.round(x / res) * res
        return np.clip(x, -rng_, rng_)

    gyro = digitise(gyro, spec.gyro_resolution, spec.gyro_range)
    accel = digitise(accel, spec.accel_resolution, spec.accel_range)
    return SiRecording(ts=ts, accel=accel, gyro=gyro, orientation=trajectory.orientation(ts),
                       spec=spec, gyro_bias=b_g, accel_bias=b_a, gyro_scale=s_g,
                       accel_scale=s_a, rate_true=w_bar, force_true=f_bar,
                       description=f"{spec.name} at {spec.rate_hz:g} Hz, "
                                   f"{trajectory.description}")


def gyro_bias_drift(ts: NDArray, change_dps: float, *, start: float = 30.0,
                    ramp: float = 60.0, axis=(0.3, -0.4, 0.866)) -> NDArray:
    """``(N, 3)`` rad/s to add to a recording's gyro: its bias changing after ``start`` (s)
    by ``change_dps`` °/s along ``axis`` (body frame, normalised), linearly over ``ramp``
    seconds (0: a step) — a MEMS gyro warming up, or whose surroundings change temperature,
    which no sensor model of :data:`SENSORS` includes (their biases walk slowly). The
    default axis is mostly vertical for a body held level, with a horizontal part that a
    6-axis filter sees as tilt."""
    ts = np.asarray(ts, dtype=np.float64)
    a = np.asarray(axis, dtype=np.float64)
    n = float(np.linalg.norm(a))
    if a.shape != (3,) or not n > 0.0:
        raise SensorError(f"axis must be a non-zero 3-vector, got {axis!r}")
    if not (math.isfinite(change_dps) and math.isfinite(start) and ramp >= 0.0):
        raise SensorError("change_dps and start must be finite and ramp >= 0, got "
                          f"{change_dps!r}, {start!r}, {ramp!r}")
    frac = (np.clip((ts - start) / ramp, 0.0, 1.0) if ramp > 0.0
            else (ts >= start).astype(np.float64))
    return math.radians(change_dps) * frac[:, None] * (a / n)[None, :]


def filter_params_for(spec: SensorSpec, **overrides):
    """:class:`~ukf_orientation.core.filter.params.FilterParams` that describe ``spec`` (its datasheet numbers):
    noise densities with the quantisation added, bias, scale and accelerometer-bias priors
    and walks, the lever arm. The modelling parameters (velocity prior, rest detection)
    keep their defaults. This is how to make a profile for a sensor one knows."""
    from ..filter.params import FilterParams

    dt = 1.0 / spec.rate_hz
    scale = math.sqrt(spec.gyro_scale_std ** 2 + float(np.mean(np.square(spec.gyro_scale_offset))))
    values = dict(
        gyro_noise_density=math.hypot(spec.gyro_noise_density,
                                      spec.gyro_resolution * math.sqrt(dt / 12.0)),
        accel_noise_density=math.hypot(spec.accel_noise_density,
                                       spec.accel_resolution * math.sqrt(dt / 12.0)),
        initial_gyro_bias_std=max(math.hypot(spec.gyro_bias_std,
                                             spec.gyro_bias_instability), 1e-6),
        # a Gauss–Markov instability read as the random walk that reaches its σ in its
        # correlation time
        gyro_bias_walk=math.hypot(spec.gyro_bias_walk, spec.gyro_bias_instability
                                  / math.sqrt(spec.bias_correlation_time)),
        gyro_scale_std=max(scale, 1e-6),
        initial_accel_bias_std=max(math.hypot(spec.accel_bias_std,
                                              spec.accel_bias_instability), 1e-6),
        accel_bias_walk=spec.accel_bias_walk,
        # the cross-axis terms as a rate-proportional attitude noise: a constant coupling
        # ε of a motion that keeps turning back is white noise of density ≈ 0.2 ε √s (the
        # factor that makes the covariance honest on the simulator's seven motion classes;
        # benchmarks/bench_sim.py --sections honesty)
        gyro_rate_noise=0.2 * spec.gyro_misalignment_std,
        lever_arm=float(np.linalg.norm(spec.lever_arm)))
    values.update(overrides)
    return FilterParams(**values)
