"""The magnetometer in the filter: a tilt-compensated heading update, the reference field
learnt from the data, disturbance rejection and an online hard-iron estimate.

Frames and units
----------------
World ENU (REP 103), z up, with **magnetic** north along +y: the horizontal part of the
Earth's field, seen in the world, points along +y, so the heading is absolute once a
magnetometer has been used (declination is not applied here; a true-north frame is the
magnetic one turned about z by it). Body x forward, y left, z up; the attitude ``q`` is
body→world, scalar-first ``(w, x, y, z)``; the attitude error is a body-side rotation
vector, ``q_true = q ⊗ exp(δθ)`` (:mod:`.reference`). The magnetometer reads the field in
tesla in the body frame (``sensor_msgs/MagneticField``, REP 145).

Heading measurement (tilt-compensated)
--------------------------------------
With the hard iron ``h`` removed, the body reading ``m`` is turned into the world,
``m_w = R(q) m``, and only its horizontal direction is used: the azimuth
``α = atan2(m_w,y, m_w,x)`` against north (π/2). A body-side error ``δθ`` turns the
measured azimuth by ``−uᵀδθ``, ``u = Rᵀẑ`` the world vertical in body axes, so the
innovation ``ν = wrap(π/2 − α)`` is a *scalar* measurement of the heading error,
``ν = uᵀδθ + n`` (``H = [uᵀ, 0 …]``), with variance ``r = mag_heading_noise² / Δt`` (Δt the
magnetometer's sample period) times the disturbance factor below. The Kalman gain
``K = P Hᵀ / (H P Hᵀ + r)`` is then restricted to what a heading may teach:

* its attitude part is projected on ``u`` — the correction is a rotation about the world
  vertical, which leaves the inclination (``Rᵀẑ``) exactly as it was;
* its gyro-bias, scale, velocity and accelerometer-bias parts are zero: nothing that later
  steers the tilt through the velocity model learns from the field, so a disturbed field
  cannot bend the inclination even indirectly. The gyro bias about the vertical is not
  learnt from the field either: the field's direction errors follow the body's path
  through the room (3–5° on BROAD's undisturbed trials, correlated over seconds), and a
  bias learnt from them turns a place's field into a drift (on BROAD's twelve trials
  1.48° → 1.46° total without it at the old bias walk 2e-5, and 1.55° → 1.42° at the default
  ``gyro_bias_walk``; the translation trials 10 and 15 most). The gyro and the rests
  keep the bias, the field the heading — **unless the disagreement lasts**: when the
  heading innovation averaged over :data:`SUSTAINED_TIME` (10 s) exceeds
  ``mag_innovation_tolerance`` of its predicted spread (``σ_ν`` below), the heading the
  gyro carries is wrong at a rate, not at a place, and the gain's gyro-bias part along
  ``u`` is the Kalman one (computed with the sample's own variance
  ``mag_heading_noise² / Δt``). Without it a wrong bias about the vertical — learnt by
  the 6-axis part of a vehicle started while moving, or a bias that jumps — carried the
  heading off the field faster than the weakened field pulled it back, and the heading
  check, weakening the field further as the gap grew, let it run away (a simulated drive:
  87° after 90 s, now within 5–27°; a 2 °/s bias step 39.6° → 25.7° heading RMS). On
  BROAD's twelve trials it never holds long enough to change a figure, and the simulated
  strong steel gains a little (2.17° → 2.11°); a bias so learnt from a lasting
  disturbance can later tilt the body's other axes a little, as any bias error does;
* the other way round, the 6-axis step leaves the heading to the field: once the field
  has set it (``FLAG_FIELD_HEADING`` of :mod:`.reference`, cleared by a reset), the
  velocity pseudo-measurement in motion corrects the tilt only (its gain along the world
  vertical is zero, its covariance in Joseph form). That pseudo-measurement assumes a
  zero mean velocity; read as a heading it turns a vehicle's accelerations, or a hand's,
  into heading errors the field then has to undo (on BROAD's twelve trials 1.42° → 1.31°
  total, the magnet trials 30, 32, 34 from 2.21 / 2.35 / 2.63° to 1.78 / 1.91 / 1.88°);
* it is scaled down wherever the heading correction would exceed
  ``mag_max_heading_rate · Δt``: a heading re-acquired after a long disturbance turns
  back smoothly instead of jumping.

Any gain is consistent with the Joseph form, ``P ← (I − K H) P (I − K H)ᵀ + K r Kᵀ``,
which is what updates the covariance (expanded: ``P − K hᵀ − h Kᵀ + (H P Hᵀ + r) K Kᵀ``
with ``h = P Hᵀ``; O(n²)). The heading variance the cap of :func:`.reference.cap_heading`
kept aside (``MEM_HEADING_EXTRA``) is put back into ``P`` before the update and the cap
applied after it, so the published heading σ is small with a good field and grows, by the
gyro's noise, while the field is rejected.

A sample taken ``a`` seconds before the filter's last IMU stamp is turned into the body
at that stamp with the last rate, ``m ← exp(−ω a) m`` (``|a| ≤ mag_max_age``): the
magnetometer may run at its own rate.

The reference field and the first heading
-----------------------------------------
Nothing about the field is assumed. The first sample sets the heading (the filter is
turned about the world vertical so that the field's horizontal part points north,
heading σ ``initial_mag_heading_std``), and the norm and dip of the reference are the
mean over the first ``mag_learn_time`` seconds (not checked). Afterwards every sample is
checked on three counts, combined into one deviation ``d`` (in tolerances)::

    d² = ((|m|/B − 1)/mag_norm_tolerance)² + ((dip − dip₀)/mag_dip_tolerance)²
         + (ν̄ / (mag_innovation_tolerance · σ_ν))²

with ``B``, ``dip₀`` the reference (dip ``atan2(−m_w,z, |m_w,xy|)``, positive downwards)
and ``ν̄`` the heading innovation averaged over :data:`INNOVATION_TIME` (1.5 s, the
correlation time of an indoor field's direction), against its predicted spread
``σ_ν² = σ_heading² + mag_heading_noise² / (2 · 1.5 s)``: a field that turns without
changing its norm or dip (steel or a magnet seen from the side) disagrees with the heading
the gyro carried. The heading variance is multiplied by ``1 + d² + D``, ``D`` the mean of
``min(d², 9)`` over about ``mag_disturbance_time`` (a field that was just disturbed is
trusted less as it comes back), and the sample is skipped for ``d > 3`` (rejected: the gyro
carries the heading meanwhile). Every sample used lets the reference follow the field
(``mag_reference_time``): a norm that differs from place to place within the rejection
bound, as across a room, becomes the reference instead of weakening every sample there.
After ``mag_relearn_time`` seconds of continuous rejection the field is taken to have
changed for good and norm and dip are learnt anew (the heading then follows the field at
the limited rate). After a reset of the filter (heading 0 again) the next acceptable
sample sets the heading.

Hard iron
---------
A body-fixed offset ``h`` (a magnetised part next to the sensor, a magnet attached to it)
is estimated by a recursive sphere fit, not by UKF states: ``|m − h|² = ρ²`` is linear in
``θ = [h, ρ² − |h|²]`` (``|m|² = 2 mᵀh + θ₄``), whose normal equations are kept as
exponentially forgotten sums (time constant ``mag_bias_time``, weight per second). The
fit is used only where the bias is observable and the sphere is a sphere: when the field
samples have spread over enough directions (the smallest standard deviation along any axis
at least ``mag_bias_min_spread`` of the radius; a turn about one axis leaves the offset
along it unobservable and the fit unused), its RMS misfit is below
``mag_bias_max_residual`` of the radius, and ``|h| ≤ max_mag_bias``. Why a separate
estimator: the offset is observable only through rotation, which is exactly what the fit's
spread gate measures, and it needs neither the attitude nor the gyro, so its errors reach
the attitude only through the (gated) heading measurement; three more UKF states would make
every 6-axis step pay for them and change its numbers, and a hard iron that moves with the
heading states would let a disturbance be read as a bias. A new offset must also be
significant: the sphere about it must fit at least twice as well (RMS misfit,
:data:`BIAS_SIGNIFICANCE`) as the sphere about the offset in use, or it is not taken — a
field that varies over the room leaves a misfit of ~2 % that a spurious offset of ~1 µT
would reduce only a little (on BROAD's calibrated sensor no window passes; a real offset of
a few µT leaves only the noise). When the accepted offset moves the field's norm by more
than the tolerance, norm and dip are learnt anew, the heading's variance is widened to
``initial_mag_heading_std²`` or to the square of what the corrected field says is the
heading error, whichever is larger (the heading so far was read with the old offset), and
the disturbance memory is cleared, so the heading follows the corrected field quickly but
at the limited rate.

One implementation
------------------
The functions here are written as scalar loops over small arrays and compiled with numba
when it is installed for the kernel path of :class:`~.ukf.OrientationUKF`; its numpy
reference path runs the same source as plain Python (:func:`plain_python`: never a
compile in that process, as the ukf node needs while a child compiles its kernels), and
without numba both do. The state
of the magnetometer lives in its own float64 vector (:data:`MAG_MEM_SIZE`), so a run
without magnetometer samples is the 6-axis filter, bit for bit.
"""
from __future__ import annotations

import math

import numpy as np

from .params import FilterParams
from .reference import FLAG_FIELD_HEADING, FLAG_INIT

def _plain(f):
    return f


try:
    if globals().get("_PLAIN_PYTHON"):     # set by plain_python(): this copy never compiles
        raise ImportError
    import numba

    _jit = numba.njit(cache=True, nogil=True)
    COMPILED = True
except ImportError:      # plain Python: the same arithmetic, slower
    _jit = _plain
    COMPILED = False

__all__ = ["MAG_LAYOUT", "MAG_MEM_SIZE", "MAG_CODES", "pack_mag_params", "mag_update",
           "mag_on_reset", "COMPILED", "MAG_SCALE", "MagResult", "plain_python"]

_PLAIN_MODULE = None


def plain_python():
    """This module once more, with every function left as plain Python (never compiled):
    what the numpy reference path of :class:`~.ukf.OrientationUKF` uses, so that a process
    that must not compile numba (the ukf node while a child compiles its kernels, see
    :mod:`.kernel_loader`) never does so for the magnetometer either. The same arithmetic as
    the compiled functions (to rounding, about 1e-12). Without numba: this module itself."""
    global _PLAIN_MODULE
    if not COMPILED or globals().get("_PLAIN_PYTHON"):
        import sys
        return sys.modules[__name__]
    if _PLAIN_MODULE is None:
        import importlib.util

        spec = importlib.util.spec_from_file_location(__name__ + "_plain", __file__)
        module = importlib.util.module_from_spec(spec)
        module._PLAIN_PYTHON = True
        spec.loader.exec_module(module)
        _PLAIN_MODULE = module
    return _PLAIN_MODULE

#: Order of the parameters in the magnetometer's packed vector (:func:`pack_mag_params`).
MAG_LAYOUT = (
    "mag_heading_noise", "mag_norm_tolerance", "mag_dip_tolerance", "mag_learn_time",
    "mag_reference_time", "mag_relearn_time", "mag_max_heading_rate", "mag_max_age",
    "initial_mag_heading_std", "mag_bias_time", "mag_bias_min_spread",
    "mag_bias_max_residual", "max_mag_bias", "max_heading_std", "max_dt",
    "mag_innovation_tolerance", "mag_disturbance_time",
)
M_NOISE, M_NORM_TOL, M_DIP_TOL, M_LEARN, M_REF_T, M_RELEARN, M_MAX_RATE, M_MAX_AGE, \
    M_HEAD0, M_BIAS_T, M_SPREAD, M_RESID, M_BIAS_MAX, M_HEAD_MAX, M_MAX_DT, M_INNOV_TOL, \
    M_DIST_T = range(len(MAG_LAYOUT))

#: Field unit of the hard-iron fit's sums (T): they are kept in multiples of 50 µT.
MAG_SCALE = 50e-6
#: Deviation ``d`` (in tolerances) beyond which a sample is rejected.
REJECT_DEVIATION = 3.0
#: Averaging time of the heading innovation the consistency check uses (s): the correlation
#: time of an indoor field's direction along a path (see ``mag_heading_noise``).
INNOVATION_TIME = 1.5
#: Averaging time of the heading innovation that tells a lasting disagreement (s): when its
#: mean over this time exceeds ``mag_innovation_tolerance`` of its predicted spread, the
#: heading the gyro carries is taken to be wrong at a rate, and the field teaches the gyro
#: bias about the vertical (the module text).
SUSTAINED_TIME = 10.0
#: A new hard-iron offset is used only if the sphere about it fits at least this much better
#: (RMS misfit ratio) than the sphere about the offset in use: an offset must explain most
#: of the misfit (a field that varies over the room leaves ~2 % that a spurious offset of
#: ~1 µT would halve only partly; a real one of a few µT leaves the noise).
BIAS_SIGNIFICANCE = 0.5

# --- the magnetometer's memory (float64; each entry with its unit)
MM_PHASE = 0         # 0: no field seen, 1: learning norm and dip, 2: learnt
MM_ALIGNED = 1       # 1 once the heading has been set from the field (0 after a reset)
MM_NORM = 2          # reference norm (T)
MM_DIP = 3           # reference dip (rad, positive down)
MM_LEARN_TIME = 4    # time spent learning (s)
MM_REJECT_TIME = 5   # continuous time rejected (s)
MM_STAMP = 6         # stamp of the last magnetometer sample (s)
MM_HAS_STAMP = 7     # 1 once a sample was seen
MM_BIAS = 8          # 3: hard-iron estimate (T, body axes)
MM_BIAS_OK = 11      # 1 once the fit has been used
MM_W = 12            # weight of the fit's sums (s)
MM_SM = 13           # 3: Σ w m (MAG_SCALE units)
MM_SMM = 16          # 6: Σ w m mᵀ (xx, xy, xz, yy, yz, zz)
MM_SY = 22           # Σ w y, y = |m|²
MM_SMY = 23          # 3: Σ w m y
MM_SYY = 26          # Σ w y²
MM_DEVIATION = 27    # deviation d of the last sample checked (tolerances)
MM_RADIUS = 28       # radius of the last accepted fit (T)
MM_INFLATE = 29      # 1: the hard iron moved, widen the heading's σ at the next update
MM_INNOV = 30        # heading innovation averaged over INNOVATION_TIME (rad)
MM_DIST = 31         # d² averaged over mag_disturbance_time (tolerances²)
MM_INNOV_LONG = 32   # heading innovation averaged over SUSTAINED_TIME (rad)
MAG_MEM_SIZE = 33

# --- result codes of :func:`mag_update`
USED, ALIGNED, WEAKENED, REJECTED, STALE, NONFINITE, REJECTED_STAMP, LEARNING = range(8)


class MagResult:
    """Names of :func:`mag_update`'s result codes (index = code)."""

    USED = USED                  # heading update with the full weight
    ALIGNED = ALIGNED            # the heading was set from the field
    WEAKENED = WEAKENED          # heading update with an inflated variance (1 ≤ d ≤ 3)
    REJECTED = REJECTED          # disturbed field (d > 3) or no horizontal field: skipped
    STALE = STALE                # filter not started, or too far from its last IMU stamp
    NONFINITE = NONFINITE        # a NaN or infinite stamp or reading
    REJECTED_STAMP = REJECTED_STAMP   # not after the previous magnetometer sample
    LEARNING = LEARNING          # heading update while norm and dip are being learnt


MAG_CODES = ("used", "aligned", "weakened", "rejected", "stale", "nonfinite",
             "rejected_stamp", "learning")


def pack_mag_params(p: FilterParams) -> np.ndarray:
    """The float64 vector of :data:`MAG_LAYOUT` for ``p``."""
    return np.array([float(getattr(p, k)) for k in MAG_LAYOUT])


# ---------------------------------------------------------------- small helpers
@_jit
def _up(q):
    """R(q)ᵀ ẑ: the world vertical in body axes."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return 2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)


@_jit
def _rotate(q, v0, v1, v2):
    """R(q) · v."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ((1.0 - 2.0 * (y * y + z * z)) * v0 + 2.0 * (x * y - w * z) * v1
            + 2.0 * (x * z + w * y) * v2,
            2.0 * (x * y + w * z) * v0 + (1.0 - 2.0 * (x * x + z * z)) * v1
            + 2.0 * (y * z - w * x) * v2,
            2.0 * (x * z - w * y) * v0 + 2.0 * (y * z + w * x) * v1
            + (1.0 - 2.0 * (x * x + y * y)) * v2)


@_jit
def _turn(v0, v1, v2, r0, r1, r2):
    """exp(r) applied to v (Rodrigues), r a rotation vector (rad)."""
    th = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    if th < 1e-12:
        return v0, v1, v2
    k0, k1, k2 = r0 / th, r1 / th, r2 / th
    c, s = math.cos(th), math.sin(th)
    d = (k0 * v0 + k1 * v1 + k2 * v2) * (1.0 - c)
    x0, x1, x2 = k1 * v2 - k2 * v1, k2 * v0 - k0 * v2, k0 * v1 - k1 * v0
    return v0 * c + x0 * s + k0 * d, v1 * c + x1 * s + k1 * d, v2 * c + x2 * s + k2 * d


@_jit
def _rotate_q(q, r0, r1, r2):
    """q ← q ⊗ exp(r), normalised (r a body-side rotation vector, rad)."""
    th = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    if th < 1e-300:
        return
    c = math.cos(0.5 * th)
    k = math.sin(0.5 * th) / th
    b0, b1, b2, b3 = c, k * r0, k * r1, k * r2
    a0, a1, a2, a3 = q[0], q[1], q[2], q[3]
    w = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    x = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    y = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
    z = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
    n = math.sqrt(w * w + x * x + y * y + z * z)
    q[0], q[1], q[2], q[3] = w / n, x / n, y / n, z / n


@_jit
def _wrap(a):
    """Angle in (−π, π]."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


@_jit
def _heading_var(P, u0, u1, u2):
    u = (u0, u1, u2)
    v = 0.0
    for r in range(3):
        for c in range(3):
            v += u[r] * P[r, c] * u[c]
    return v


@_jit
def _scale_heading(P, u0, u1, u2, f):
    """P ← T P Tᵀ with T = I + (f − 1) u uᵀ on the attitude rows: the heading's standard
    deviation (and its correlations) times ``f``."""
    u = (u0, u1, u2)
    g = f - 1.0
    n = P.shape[0]
    for c in range(n):
        s = u[0] * P[0, c] + u[1] * P[1, c] + u[2] * P[2, c]
        for r in range(3):
            P[r, c] += g * u[r] * s
    for r in range(n):
        s = P[r, 0] * u[0] + P[r, 1] * u[1] + P[r, 2] * u[2]
        for c in range(3):
            P[r, c] += g * s * u[c]


# ---------------------------------------------------------------- the heading
@_jit
def _unstash(P, mem, heading_extra_index, u0, u1, u2):
    """The heading variance the cap kept aside, back into ``P``."""
    extra = mem[heading_extra_index]
    if extra > 0.0:
        v = _heading_var(P, u0, u1, u2)
        _scale_heading(P, u0, u1, u2, math.sqrt((v + extra) / v))
        mem[heading_extra_index] = 0.0


@_jit
def _align(q, P, mem, heading_extra_index, phi, var0):
    """Turn ``q`` about the world vertical by ``phi`` (rad) and make the heading
    independent of the rest of the state with variance ``var0`` (rad²)."""
    u0, u1, u2 = _up(q)
    _rotate_q(q, phi * u0, phi * u1, phi * u2)
    u0, u1, u2 = _up(q)
    _scale_heading(P, u0, u1, u2, 0.0)         # the heading's row and column removed
    u = (u0, u1, u2)
    for r in range(3):
        for c in range(3):
            P[r, c] += var0 * u[r] * u[c]
    mem[heading_extra_index] = 0.0


@_jit
def _heading_update(q, x, P, mem, heading_extra_index, nu, r, max_step, max_std, rb):
    """The scalar heading update of the module text (in place); returns the heading
    correction made (rad). With ``rb > 0`` (rad², a lasting disagreement) the gyro bias
    about the vertical learns from it too, its gain computed with the variance ``rb``."""
    n = P.shape[0]
    u0, u1, u2 = _up(q)
    _unstash(P, mem, heading_extra_index, u0, u1, u2)
    h = np.empty(n)                      # P Hᵀ
    for i in range(n):
        h[i] = P[i, 0] * u0 + P[i, 1] * u1 + P[i, 2] * u2
    s0 = h[0] * u0 + h[1] * u1 + h[2] * u2
    s = s0 + r
    k = np.zeros(n)
    ka = (h[0] * u0 + h[1] * u1 + h[2] * u2) / s       # attitude gain along u
    step = ka * nu
    if abs(step) > max_step:
        ka *= max_step / abs(step)
    k[0], k[1], k[2] = ka * u0, ka * u1, ka * u2
    if rb > 0.0:
        kb = (h[3] * u0 + h[4] * u1 + h[5] * u2) / (s0 + rb)
        k[3], k[4], k[5] = kb * u0, kb * u1, kb * u2
    for i in range(n):                   # Joseph form, expanded
        for j in range(i, n):
            v = P[i, j] - k[i] * h[j] - h[i] * k[j] + s * k[i] * k[j]
            P[i, j] = v
            P[j, i] = v
    _rotate_q(q, k[0] * nu, k[1] * nu, k[2] * nu)
    for i in range(3):
        x[i] += k[3 + i] * nu
    u0, u1, u2 = _up(q)
    v = _heading_var(P, u0, u1, u2)
    if v > max_std * max_std:
        _scale_heading(P, u0, u1, u2, max_std / math.sqrt(v))
        mem[heading_extra_index] += v - max_std * max_std
    return ka * nu


# ---------------------------------------------------------------- hard iron
@_jit
def _solve4(A, b, out):
    """Solve the symmetric positive definite 4×4 system ``A out = b`` (Cholesky); False if
    it is not positive definite."""
    L = np.zeros((4, 4))
    for j in range(4):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not (s > 0.0):
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, 4):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
    y = np.empty(4)
    for i in range(4):
        t = b[i]
        for k in range(i):
            t -= L[i, k] * y[k]
        y[i] = t / L[i, i]
    for i in range(3, -1, -1):
        t = y[i]
        for k in range(i + 1, 4):
            t -= L[k, i] * out[k]
        out[i] = t / L[i, i]
    return True


@_jit
def _fit_hard_iron(magmem, m0, m1, m2, dt, mp):
    """Add one raw reading (T) to the sphere fit's sums (weight ``dt`` s, forgetting with
    ``mag_bias_time``) and, where the fit may be used, return its offset (T) and radius
    (T): ``(ok, h0, h1, h2, radius)``."""
    lam = math.exp(-dt / mp[M_BIAS_T])
    a0, a1, a2 = m0 / MAG_SCALE, m1 / MAG_SCALE, m2 / MAG_SCALE
    y = a0 * a0 + a1 * a1 + a2 * a2
    for i in range(MM_W, MM_SYY + 1):
        magmem[i] *= lam
    magmem[MM_W] += dt
    magmem[MM_SM] += dt * a0
    magmem[MM_SM + 1] += dt * a1
    magmem[MM_SM + 2] += dt * a2
    magmem[MM_SMM] += dt * a0 * a0
    magmem[MM_SMM + 1] += dt * a0 * a1
    magmem[MM_SMM + 2] += dt * a0 * a2
    magmem[MM_SMM + 3] += dt * a1 * a1
    magmem[MM_SMM + 4] += dt * a1 * a2
    magmem[MM_SMM + 5] += dt * a2 * a2
    magmem[MM_SY] += dt * y
    magmem[MM_SMY] += dt * a0 * y
    magmem[MM_SMY + 1] += dt * a1 * y
    magmem[MM_SMY + 2] += dt * a2 * y
    magmem[MM_SYY] += dt * y * y
    W = magmem[MM_W]
    if mp[M_SPREAD] <= 0.0 or W < 0.2 * mp[M_BIAS_T]:
        return False, 0.0, 0.0, 0.0, 0.0
    mu0, mu1, mu2 = magmem[MM_SM] / W, magmem[MM_SM + 1] / W, magmem[MM_SM + 2] / W
    A = np.empty((4, 4))
    b = np.empty(4)
    sm = (MM_SMM, MM_SMM + 1, MM_SMM + 2, MM_SMM + 1, MM_SMM + 3, MM_SMM + 4,
          MM_SMM + 2, MM_SMM + 4, MM_SMM + 5)
    for i in range(3):
        for j in range(3):
            A[i, j] = 4.0 * magmem[sm[3 * i + j]]
        A[i, 3] = A[3, i] = 2.0 * magmem[MM_SM + i]
        b[i] = 2.0 * magmem[MM_SMY + i]
    A[3, 3] = W
    b[3] = magmem[MM_SY]
    th = np.empty(4)
    if not _solve4(A, b, th):
        return False, 0.0, 0.0, 0.0, 0.0
    rho2 = th[3] + th[0] * th[0] + th[1] * th[1] + th[2] * th[2]
    if not (rho2 > 0.0):
        return False, 0.0, 0.0, 0.0, 0.0
    ss = magmem[MM_SYY] - (th[0] * b[0] + th[1] * b[1] + th[2] * b[2] + th[3] * b[3])
    resid = math.sqrt(max(ss, 0.0) / W) / (2.0 * rho2)
    if resid > mp[M_RESID]:
        return False, 0.0, 0.0, 0.0, 0.0
    # the samples' covariance (MAG_SCALE² units), for both checks below
    s00 = magmem[MM_SMM] / W - mu0 * mu0
    s01 = magmem[MM_SMM + 1] / W - mu0 * mu1
    s02 = magmem[MM_SMM + 2] / W - mu0 * mu2
    s11 = magmem[MM_SMM + 3] / W - mu1 * mu1
    s12 = magmem[MM_SMM + 4] / W - mu1 * mu2
    s22 = magmem[MM_SMM + 5] / W - mu2 * mu2
    # significance: the misfit of the sphere about the offset in use, c (the variance of
    # |m − c|² = y − 2 mᵀc + |c|² over the samples, from the same sums)
    c0 = magmem[MM_BIAS] / MAG_SCALE
    c1 = magmem[MM_BIAS + 1] / MAG_SCALE
    c2 = magmem[MM_BIAS + 2] / MAG_SCALE
    ybar = magmem[MM_SY] / W
    vy = magmem[MM_SYY] / W - ybar * ybar
    cy = (c0 * (magmem[MM_SMY] / W - mu0 * ybar) + c1 * (magmem[MM_SMY + 1] / W - mu1 * ybar)
          + c2 * (magmem[MM_SMY + 2] / W - mu2 * ybar))
    cc = (c0 * c0 * s00 + c1 * c1 * s11 + c2 * c2 * s22
          + 2.0 * c0 * c1 * s01 + 2.0 * c0 * c2 * s02 + 2.0 * c1 * c2 * s12)
    vc = max(vy - 4.0 * cy + 4.0 * cc, 0.0)
    rc2 = ybar - 2.0 * (c0 * mu0 + c1 * mu1 + c2 * mu2) + c0 * c0 + c1 * c1 + c2 * c2
    if rc2 > 0.0 and resid > BIAS_SIGNIFICANCE * math.sqrt(vc) / (2.0 * rc2):
        return False, 0.0, 0.0, 0.0, 0.0
    # spread: the samples' covariance minus τ I positive definite (leading minors)
    tau = (mp[M_SPREAD] * mp[M_SPREAD]) * rho2
    c00, c01, c02 = s00 - tau, s01, s02
    c11, c12, c22 = s11 - tau, s12, s22 - tau
    det2 = c00 * c11 - c01 * c01
    det3 = c00 * (c11 * c22 - c12 * c12) - c01 * (c01 * c22 - c12 * c02) \
        + c02 * (c01 * c12 - c11 * c02)
    if not (c00 > 0.0 and det2 > 0.0 and det3 > 0.0):
        return False, 0.0, 0.0, 0.0, 0.0
    h0, h1, h2 = th[0] * MAG_SCALE, th[1] * MAG_SCALE, th[2] * MAG_SCALE
    if math.sqrt(h0 * h0 + h1 * h1 + h2 * h2) > mp[M_BIAS_MAX]:
        return False, 0.0, 0.0, 0.0, 0.0
    return True, h0, h1, h2, math.sqrt(rho2) * MAG_SCALE


# ---------------------------------------------------------------- the sample
@_jit
def mag_on_reset(magmem):
    """The filter was (re)initialised with heading 0: the next acceptable sample sets the
    heading again (the learnt field and hard iron are kept)."""
    magmem[MM_ALIGNED] = 0.0


@_jit
def _mag_dt(magmem, stamp, mp):
    """The time since the previous magnetometer sample (s, at most ``max_dt``; 0 for the
    first), the stamp remembered; −1 for a stamp that does not advance (nothing kept)."""
    if magmem[MM_HAS_STAMP] > 0.0:
        dt = stamp - magmem[MM_STAMP]
        if not (dt > 0.0):
            return -1.0
        dt = min(dt, mp[M_MAX_DT])
    else:
        dt = 0.0
    magmem[MM_STAMP] = stamp
    magmem[MM_HAS_STAMP] = 1.0
    return dt


@_jit
def _track_hard_iron(magmem, m0, m1, m2, dt, mp):
    """The hard-iron fit with one more reading (T) over ``dt`` (s); an offset that moved by
    more than the norm tolerance sends the field back to learning, its heading doubtful."""
    ok, h0, h1, h2, rad = _fit_hard_iron(magmem, m0, m1, m2, dt, mp)
    if ok:
        d0 = h0 - magmem[MM_BIAS]
        d1 = h1 - magmem[MM_BIAS + 1]
        d2 = h2 - magmem[MM_BIAS + 2]
        moved = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        magmem[MM_BIAS], magmem[MM_BIAS + 1], magmem[MM_BIAS + 2] = h0, h1, h2
        magmem[MM_BIAS_OK] = 1.0
        magmem[MM_RADIUS] = rad
        if magmem[MM_PHASE] > 0.0 and moved > mp[M_NORM_TOL] * magmem[MM_NORM]:
            magmem[MM_PHASE] = 1.0           # the field seen anew: learn norm and dip
            magmem[MM_LEARN_TIME] = 0.0
            magmem[MM_REJECT_TIME] = 0.0
            magmem[MM_INFLATE] = 1.0         # and the heading taken from it is doubtful


@_jit
def _field_in_world(q, magmem, rate, age, m0, m1, m2):
    """The reading (T) without the hard iron, turned into the body at the filter's stamp
    (``age`` s later, at body ``rate`` rad/s), then into the world: ``(ok, norm T, dip
    rad, heading innovation rad)``; not ok without a horizontal field."""
    b0 = m0 - magmem[MM_BIAS]
    b1 = m1 - magmem[MM_BIAS + 1]
    b2 = m2 - magmem[MM_BIAS + 2]
    b0, b1, b2 = _turn(b0, b1, b2, -rate[0] * age, -rate[1] * age, -rate[2] * age)
    w0, w1, w2 = _rotate(q, b0, b1, b2)
    norm = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
    hor = math.sqrt(w0 * w0 + w1 * w1)
    if not (norm > 0.0) or hor < 1e-3 * norm:
        return False, norm, 0.0, 0.0
    dip = math.atan2(-w2, hor)
    nu = _wrap(0.5 * math.pi - math.atan2(w1, w0))
    return True, norm, dip, nu


@_jit
def _set_heading(q, P, mem, magmem, flags, heading_extra_index, nu, var0):
    """The heading taken from the field (innovation ``nu`` rad, variance ``var0`` rad²):
    the filter's first field, or the first after a reset of the filter."""
    magmem[MM_INNOV] = 0.0
    magmem[MM_INNOV_LONG] = 0.0
    _align(q, P, mem, heading_extra_index, nu, var0)
    magmem[MM_ALIGNED] = 1.0
    flags[FLAG_FIELD_HEADING] = True


@_jit
def _start_reference(magmem, norm, dip):
    """The first field seen: the reference norm (T) and dip (rad) start from it."""
    magmem[MM_NORM] = norm
    magmem[MM_DIP] = dip
    magmem[MM_PHASE] = 1.0
    magmem[MM_LEARN_TIME] = 0.0
    magmem[MM_REJECT_TIME] = 0.0
    magmem[MM_DEVIATION] = 0.0


@_jit
def _innovation_spread(q, P, mem, magmem, heading_extra_index, nu, dt, mp):
    """The heading innovation ``nu`` (rad) averaged over INNOVATION_TIME and
    SUSTAINED_TIME, and the predicted spread of the short average (rad)."""
    if dt > 0.0:
        magmem[MM_INNOV] += (1.0 - math.exp(-dt / INNOVATION_TIME)) * (nu - magmem[MM_INNOV])
        magmem[MM_INNOV_LONG] += (1.0 - math.exp(-dt / SUSTAINED_TIME)) * (
            nu - magmem[MM_INNOV_LONG])
    u0, u1, u2 = _up(q)
    return math.sqrt(_heading_var(P, u0, u1, u2) + mem[heading_extra_index]
                     + mp[M_NOISE] * mp[M_NOISE] / (2.0 * INNOVATION_TIME))


@_jit
def _learn_reference(magmem, norm, dip, dt, mp):
    """Learning: the reference norm (T) and dip (rad) as the running mean, no check."""
    t = magmem[MM_LEARN_TIME] + dt
    magmem[MM_LEARN_TIME] = t
    k = dt / t if t > 0.0 else 1.0
    magmem[MM_NORM] += k * (norm - magmem[MM_NORM])
    magmem[MM_DIP] += k * (dip - magmem[MM_DIP])
    if t >= mp[M_LEARN]:
        magmem[MM_PHASE] = 2.0


@_jit
def _check_field(magmem, norm, dip, dt, aligned, sv, mp):
    """The learnt field against this one (norm T, dip rad) and, once aligned, the averaged
    innovation against its spread ``sv`` (rad): ``(code, d²)``, the code USED, WEAKENED or
    REJECTED (a lasting rejection: the field learnt anew); the reference follows the
    samples used."""
    dn = (norm / magmem[MM_NORM] - 1.0) / mp[M_NORM_TOL]
    dd = (dip - magmem[MM_DIP]) / mp[M_DIP_TOL]
    d2 = dn * dn + dd * dd
    if aligned:                      # the heading the gyro carried, against the field's
        dh = magmem[MM_INNOV] / (mp[M_INNOV_TOL] * sv)
        d2 += dh * dh
    if dt > 0.0:                     # the memory of recent deviations
        magmem[MM_DIST] += (1.0 - math.exp(-dt / mp[M_DIST_T])) * (
            min(d2, REJECT_DEVIATION * REJECT_DEVIATION) - magmem[MM_DIST])
    if d2 > REJECT_DEVIATION * REJECT_DEVIATION:
        magmem[MM_DEVIATION] = math.sqrt(d2)
        magmem[MM_REJECT_TIME] += dt
        if magmem[MM_REJECT_TIME] > mp[M_RELEARN]:     # a new field: learn it
            magmem[MM_PHASE] = 1.0
            magmem[MM_LEARN_TIME] = 0.0
            magmem[MM_REJECT_TIME] = 0.0
            magmem[MM_NORM] = norm
            magmem[MM_DIP] = dip
        return REJECTED, d2
    magmem[MM_REJECT_TIME] = 0.0
    code = USED if d2 < 1.0 else WEAKENED
    # follow a field that changes slowly or from place to place (every sample used)
    k = 1.0 - math.exp(-dt / mp[M_REF_T])
    magmem[MM_NORM] += k * (norm - magmem[MM_NORM])
    magmem[MM_DIP] += k * (dip - magmem[MM_DIP])
    return code, d2


@_jit
def _widen_after_new_iron(q, P, mem, magmem, heading_extra_index, nu, var0):
    """A heading read with the old hard iron: as unsure as a first one (``var0`` rad²), or
    as far off as the corrected field says (``nu`` rad), its disturbances forgotten."""
    magmem[MM_INFLATE] = 0.0
    magmem[MM_INNOV] = nu
    magmem[MM_INNOV_LONG] = 0.0
    magmem[MM_DIST] = 0.0
    u0, u1, u2 = _up(q)
    _unstash(P, mem, heading_extra_index, u0, u1, u2)
    v = _heading_var(P, u0, u1, u2)
    target = max(var0, nu * nu)
    if v < target:
        _scale_heading(P, u0, u1, u2, math.sqrt(target / v))


@_jit
def mag_update(q, x, P, mem, magmem, flags, filter_stamp, rate, stamp, m,
               heading_extra_index, mp):
    """One magnetometer sample ``m`` (T, body frame) taken at ``stamp`` (s) into the filter
    state (``q``, ``x``, ``P``, ``mem``, ``flags`` of :mod:`.reference`, in place; of the
    vector states ``x`` only the gyro bias about the vertical may move, and only under a
    lasting disagreement: otherwise the field teaches the heading alone) whose last IMU
    sample was at ``filter_stamp`` with body rate ``rate`` (rad/s); ``magmem``
    (:data:`MAG_MEM_SIZE`,) the magnetometer's memory, ``mp`` :func:`pack_mag_params`.
    Once the field has set the heading, ``flags[FLAG_FIELD_HEADING]`` tells the 6-axis
    step that the heading is the field's (its velocity model then leaves it alone; a reset
    of the filter clears the flag). Returns a result code (:class:`MagResult`)."""
    m0, m1, m2 = m[0], m[1], m[2]
    if not (math.isfinite(stamp) and math.isfinite(m0) and math.isfinite(m1)
            and math.isfinite(m2)):
        return NONFINITE
    dt = _mag_dt(magmem, stamp, mp)
    if dt < 0.0:
        return REJECTED_STAMP
    if dt > 0.0:                         # the hard iron (needs no attitude)
        _track_hard_iron(magmem, m0, m1, m2, dt, mp)
    age = filter_stamp - stamp
    if not flags[FLAG_INIT] or not (abs(age) <= mp[M_MAX_AGE]):
        return STALE
    ok, norm, dip, nu = _field_in_world(q, magmem, rate, age, m0, m1, m2)
    if not ok:
        return REJECTED
    var0 = mp[M_HEAD0] * mp[M_HEAD0]
    phase = magmem[MM_PHASE]
    if phase == 0.0:                     # the first field: the reference starts here
        _start_reference(magmem, norm, dip)
        _set_heading(q, P, mem, magmem, flags, heading_extra_index, nu, var0)
        return ALIGNED
    aligned = magmem[MM_ALIGNED] > 0.0
    sv = _innovation_spread(q, P, mem, magmem, heading_extra_index, nu, dt, mp)
    d2 = 0.0
    code = LEARNING
    if phase == 1.0:
        _learn_reference(magmem, norm, dip, dt, mp)
    else:
        code, d2 = _check_field(magmem, norm, dip, dt, aligned, sv, mp)
        if code == REJECTED:
            return REJECTED
    magmem[MM_DEVIATION] = math.sqrt(d2)
    if not aligned:                      # after a reset of the filter
        _set_heading(q, P, mem, magmem, flags, heading_extra_index, nu, var0)
        return ALIGNED
    if dt <= 0.0:
        return code
    if magmem[MM_INFLATE] > 0.0:
        _widen_after_new_iron(q, P, mem, magmem, heading_extra_index, nu, var0)
    r = mp[M_NOISE] * mp[M_NOISE] / dt * (1.0 + d2 + magmem[MM_DIST])
    rb = 0.0                             # a lasting disagreement: the gyro's rate is off
    if abs(magmem[MM_INNOV_LONG]) > mp[M_INNOV_TOL] * sv:
        rb = mp[M_NOISE] * mp[M_NOISE] / dt
    _heading_update(q, x, P, mem, heading_extra_index, nu, r, mp[M_MAX_RATE] * dt,
                    mp[M_HEAD_MAX], rb)
    return code
