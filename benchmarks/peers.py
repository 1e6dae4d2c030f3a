"""Adapters that run standard attitude filters on calibrated SI data, for the benchmarks.

Development-only: ``vqf``, ``ahrs`` and ``imufusion`` are benchmark extras, never imported
by the ``ukf_orientation`` package itself.

Every adapter has the signature ``run(ts, accel, gyro, q0, **params) -> (N, 4)``:

* ``ts`` ``(N,)`` seconds; the step for sample ``i`` uses the real ``ts[i] - ts[i-1]``
  (the recordings have ~9.6 ms median steps with jitter). The libraries' batch APIs only
  take a fixed ``frequency``/``Dt``, so the adapters call the libraries' own per-sample
  update methods with the per-sample ``dt`` instead.
* ``accel`` m/s², ``gyro`` rad/s, body frame (x forward, y left, z up); the caller has
  already zeroed the gyro during the detected frozen-gyro samples.
* ``q0`` the body→world scalar-first start attitude (from the first accelerometer sample).
* output: body→world scalar-first quaternions, one per sample (``out[0] = q0``).

Frame conventions checked against Vicon: the ahrs Madgwick, Mahony, EKF (``frame='NED'``,
whose reference ``a_ref = [0, 0, 1]`` is exactly our "accelerometer reads +z up at rest")
and UKF (default ``a_ref = [0, 0, 1]``) all propagate ``q ⊗ ω`` and predict the
accelerometer as ``Rᵀ [0, 0, 1]``, i.e. they use our convention unchanged; imufusion's
default NWU convention (z up) likewise.

9-D adapters (``PEERS_9D`` / :func:`available_peers_9d`) have the signature ``run(ts, accel,
gyro, mag, q0, **params) -> (N, 4)`` with ``mag`` ``(N, 3)`` in **tesla** (SI, REP 145; each
adapter converts to what its library takes) and ``q0`` the body→ENU start attitude from the
first accelerometer and magnetometer samples (:func:`initial_attitude_9d`: magnetic north
along +y). Their outputs are body→ENU with magnetic north along +y, the frame our filter
gives with a magnetometer. The libraries' world frames, checked on a synthetic rotation
(roll 0.4, pitch −0.3, yaw 2.0 rad, a 50 µT field with 60° dip, gyro ~0: each filter run to
convergence and its output compared with the truth through every candidate frame change):

* VQF ``quat9D``: ENU (x east, y magnetic north, z up) unchanged (0.001°);
* ahrs ``Madgwick.updateMARG``: NWU — its reference field is ``b = [b_x, 0, b_z]``
  (magnetic north along x, z up, accelerometer predicted as ``Rᵀ [0, 0, 1]``), so
  ``q_ENU = Rz(+90°) ⊗ q_NWU`` (0.06–0.4°, Madgwick's gradient-step limit cycle; every
  other candidate 90–180° off). It normalises the magnetometer (any unit; the docstring says
  nT) and returns ``q`` unchanged when the gyro is exactly zero;
* imufusion ``Ahrs.update`` with ``convention = CONVENTION_ENU``: ENU unchanged (0.000°).
  Note: ``AhrsSettings(convention=...)`` as a keyword is silently ignored by imufusion
  1.3.3 (the setting stays NWU); the attribute must be assigned after construction.

``STEPPERS`` builds, for the cost measurement, a closure doing exactly one library update
per call (the same call the adapters make).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

GRAVITY = 9.80665


def _dts(ts: np.ndarray) -> np.ndarray:
    d = np.empty_like(ts)
    d[0] = 0.0
    d[1:] = np.diff(ts)
    return d


# ---- gyro integration -------------------------------------------------------------------
def run_gyro(ts, accel, gyro, q0):
    """q ← q ⊗ exp(ω dt), from ``q0``; no accelerometer correction."""
    dts = _dts(ts)
    out = np.empty((len(ts), 4))
    w, x, y, z = (float(v) for v in q0)
    out[0] = (w, x, y, z)
    for i in range(1, len(ts)):
        gx, gy, gz = gyro[i]
        dt = dts[i]
        th = math.sqrt(gx * gx + gy * gy + gz * gz) * dt
        if th > 0.0:
            c = math.cos(0.5 * th)
            k = math.sin(0.5 * th) / th * dt
            bw, bx, by, bz = c, k * gx, k * gy, k * gz
            w, x, y, z = (w * bw - x * bx - y * by - z * bz,
                          w * bx + x * bw + y * bz - z * by,
                          w * by - x * bz + y * bw + z * bx,
                          w * bz + x * by - y * bx + z * bw)
            n = math.sqrt(w * w + x * x + y * y + z * z)
            w, x, y, z = w / n, x / n, y / n, z / n
        out[i] = (w, x, y, z)
    return out


# ---- ahrs ---------------------------------------------------------------------------------
def run_madgwick(ts, accel, gyro, q0, gain=0.033):
    from ahrs.filters import Madgwick

    f = Madgwick(gain=float(gain), q0=np.asarray(q0, dtype=float))
    dts = _dts(ts)
    out = np.empty((len(ts), 4))
    q = out[0] = np.asarray(q0, dtype=float)
    for i in range(1, len(ts)):
        q = out[i] = f.updateIMU(q, gyro[i], accel[i], dt=dts[i])
    return out


def run_mahony(ts, accel, gyro, q0, k_P=1.0, k_I=0.3):
    from ahrs.filters import Mahony

    f = Mahony(k_P=float(k_P), k_I=float(k_I), q0=np.asarray(q0, dtype=float))
    dts = _dts(ts)
    out = np.empty((len(ts), 4))
    q = out[0] = np.asarray(q0, dtype=float)
    for i in range(1, len(ts)):
        q = out[i] = f.updateIMU(q, gyro[i], accel[i], dt=dts[i])
    return out


#: Initial quaternion covariance given to the ahrs EKF/UKF: the start attitude is known to
#: ~1° (std 0.01 per quaternion component). The EKF's library default, P = I4, makes its
#: additive 4-D correction leak heading early on (mean total +2.3° on sets 1–6).
P0_VAR = 1e-4


def run_ekf(ts, accel, gyro, q0, var_gyr=0.3 ** 2, var_acc=0.5 ** 2, P0=P0_VAR):
    from ahrs.filters import EKF

    # frame='NED' (the default) means a_ref = [0, 0, 1]: the accelerometer reads +z up.
    f = EKF(var_gyr=float(var_gyr), var_acc=float(var_acc), frame="NED",
            q0=np.asarray(q0, dtype=float), P=np.eye(4) * float(P0))
    dts = _dts(ts)
    out = np.empty((len(ts), 4))
    q = out[0] = np.asarray(q0, dtype=float)
    for i in range(1, len(ts)):
        q = out[i] = f.update(q, gyro[i], accel[i], dt=dts[i])
    return out


def run_ahrs_ukf(ts, accel, gyro, q0, q_var=1e-4, r_var=1e-2, P0=P0_VAR):
    from ahrs.filters import UKF

    f = UKF(q0=np.asarray(q0, dtype=float), P=np.eye(4) * float(P0),
            process_noise_covariance=np.eye(4) * float(q_var),
            measurement_noise_covariance=np.eye(3) * float(r_var))
    # UKF.update does not normalise the accelerometer (only its batch path does).
    acc = accel / np.linalg.norm(accel, axis=1, keepdims=True)
    dts = _dts(ts)
    out = np.empty((len(ts), 4))
    q = out[0] = np.asarray(q0, dtype=float)
    for i in range(1, len(ts)):
        q = out[i] = f.update(q, gyro[i], acc[i], dt=dts[i])
    return out


# ---- imufusion ----------------------------------------------------------------------------
def _fusion(gain: float, accel_rejection: float, dt0: float):
    import imufusion

    a = imufusion.Ahrs()
    s = imufusion.AhrsSettings(
        sample_rate=1.0 / dt0, convention=imufusion.CONVENTION_NWU, gain=float(gain),
        gyroscope_range=0.0,                      # 0: overrange detection off
        acceleration_rejection=float(accel_rejection),   # degrees; 0: off
        magnetic_rejection=0.0,
        rejection_timeout=5.0 if accel_rejection > 0 else 0.0)
    a.set_settings(s)
    return a


def run_imufusion(ts, accel, gyro, q0, gain=0.5, accel_rejection=0.0):
    """imufusion.Ahrs.update_no_magnetometer (gyro °/s, accel g); per-sample period."""
    dts = _dts(ts)
    a = _fusion(gain, accel_rejection, float(np.median(dts[1:])))
    a.skip_startup()                       # no start-up gain ramp: we initialise ourselves
    a.set_quaternion(np.asarray(q0, dtype=float))
    g_dps = np.ascontiguousarray(np.degrees(gyro))
    a_g = np.ascontiguousarray(accel / GRAVITY)
    out = np.empty((len(ts), 4))
    out[0] = q0
    for i in range(1, len(ts)):
        a.set_sample_period(float(dts[i]))
        a.update_no_magnetometer(g_dps[i], a_g[i])
        out[i] = a.get_quaternion()
    return out


# ---- VQF ------------------------------------------------------------------------------------
def run_vqf(ts, accel, gyro, q0, tauAcc=3.0, motionBiasEstEnabled=True,
            restBiasEstEnabled=True):
    """VQF (Laidig & Seel 2023, ``pip install vqf``), 6-D: its C++ batch update at the
    median sample time (it takes a fixed rate; the stamps' jitter is ignored). It levels
    itself from the first accelerometer samples, so ``q0`` is not used; its quaternion is
    sensor→earth (z up), i.e. our body→world."""
    from vqf import VQF

    dts = np.diff(ts)
    ts_ = float(np.median(dts)) if dts.size else 0.01
    f = VQF(ts_, tauAcc=float(tauAcc), motionBiasEstEnabled=bool(motionBiasEstEnabled),
            restBiasEstEnabled=bool(restBiasEstEnabled))
    out = f.updateBatch(np.ascontiguousarray(gyro, dtype=np.float64),
                        np.ascontiguousarray(accel, dtype=np.float64))
    return np.asarray(out["quat6D"])


# ---- registry -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Peer:
    """A peer filter: its adapter, its library defaults and its tuning grids."""

    key: str
    label: str
    run: Callable
    defaults: dict
    grid: tuple[dict, ...] = ()          # full tuning grid (library defaults included)
    quick_grid: tuple[dict, ...] = ()
    note: str = ""
    tuned: bool = True
    #: relative cost per sample, for ordering the work (longest first)
    weight: float = 1.0
    #: parameters whose lowest grid value is a natural floor (not a grid edge to widen)
    floors: tuple[str, ...] = ()


def _product(**axes) -> tuple[dict, ...]:
    import itertools

    names = list(axes)
    return tuple(dict(zip(names, vals)) for vals in itertools.product(*axes.values()))


def _with_default(grid: tuple[dict, ...], default: dict) -> tuple[dict, ...]:
    return grid if default in grid else grid + (default,)


def available_peers() -> list[Peer]:
    """The peers whose libraries import (ahrs UKF only if ``ahrs.filters`` has one)."""
    peers = [Peer("gyro", "gyro integration", run_gyro, {}, ({},), ({},),
                  note="q ← q ⊗ exp(ω dt) from the accel-levelled first attitude",
                  tuned=False, weight=0.3)]
    try:
        import ahrs.filters as af
    except ImportError:
        af = None
    if af is not None:
        d = {"gain": 0.033}
        peers.append(Peer(
            "madgwick", "ahrs Madgwick", run_madgwick, d,
            _with_default(_product(gain=(0.01, 0.05, 0.1, 0.2, 0.3, 0.5, 0.8, 1.2)), d),
            _product(gain=(0.033, 0.3)), weight=1.0))
        d = {"k_P": 1.0, "k_I": 0.3}
        peers.append(Peer(
            "mahony", "ahrs Mahony", run_mahony, d,
            _with_default(_product(k_P=(0.5, 1.0, 2.0, 4.0, 8.0, 16.0), k_I=(1e-6, 0.05, 0.3)), d),
            _product(k_P=(1.0, 4.0), k_I=(1e-6, 0.3)), weight=1.3, floors=("k_I",),
            note="k_I = 1e-6 stands for 0 (ahrs rejects k_I <= 0)"))
        d = {"var_gyr": 0.3 ** 2, "var_acc": 0.5 ** 2}
        peers.append(Peer(
            "ekf", "ahrs EKF", run_ekf, d,
            _with_default(
                _product(var_gyr=(0.3 ** 2,), var_acc=(0.003, 0.01, 0.03, 0.1, 0.25, 1.0))
                + _product(var_gyr=(0.1 ** 2, 1.0), var_acc=(0.03,)), d),
            _product(var_gyr=(0.3 ** 2,), var_acc=(0.03, 0.25)), weight=3.0,
            note=f"initial covariance P = {P0_VAR:g}·I4 (library default I4)"))
        if hasattr(af, "UKF"):
            d = {"q_var": 1e-4, "r_var": 1e-2}
            peers.append(Peer(
                "ahrs_ukf", "ahrs UKF", run_ahrs_ukf, d,
                _with_default(_product(q_var=(1e-6, 1e-5, 1e-4), r_var=(1e-2, 1e-1, 1.0))
                              + _product(q_var=(1e-6, 1e-5), r_var=(3.0,)), d),
                _product(q_var=(1e-5, 1e-4), r_var=(1e-2, 0.3)), weight=10.0,
                note="process_noise_covariance = q_var·I4 (per step), "
                     f"measurement_noise_covariance = r_var·I3, P = {P0_VAR:g}·I4 "
                     "(library default 0.01·I4); q_var >= 1e-3 breaks its Cholesky"))
    try:
        import vqf  # noqa: F401
    except ImportError:
        vqf = None
    if vqf is not None:
        d = {"tauAcc": 3.0}
        peers.append(Peer(
            "vqf", "VQF", run_vqf, d,
            _with_default(_product(tauAcc=(0.5, 1.0, 2.0, 3.0, 5.0, 8.0)), d),
            _product(tauAcc=(1.0, 3.0)), weight=0.1,
            note="6-D, motion and rest bias estimation on, fixed rate = median dt"))
    try:
        import imufusion  # noqa: F401
    except ImportError:
        imufusion = None
    if imufusion is not None:
        d = {"gain": 0.5, "accel_rejection": 0.0}
        peers.append(Peer(
            "imufusion", "imufusion", run_imufusion, d,
            _with_default(_product(gain=(0.25, 0.5, 1.0, 2.0, 4.0, 8.0),
                                   accel_rejection=(0.0, 10.0, 20.0, 40.0)), d),
            _product(gain=(0.5, 2.0), accel_rejection=(0.0, 10.0)), weight=0.2,
            floors=("accel_rejection",),
            note="acceleration_rejection in degrees (0: off), rejection_timeout 5 s"))
    return peers


def format_params(params: dict) -> str:
    if not params:
        return "—"
    return ", ".join(f"{k}={v:g}" for k, v in params.items())


# ---- one-update closures for the cost measurement ----------------------------------------
def make_steppers(ts, accel, gyro, q0, tuned: dict[str, dict]) -> dict[str, Callable[[int], None]]:
    """``{key: step(i)}``; ``step(i)`` performs the one library update for sample ``i``
    (``i >= 1``), exactly as the adapters do."""
    dts = _dts(ts)
    steppers: dict[str, Callable[[int], None]] = {}
    q0 = np.asarray(q0, dtype=float)
    try:
        from ahrs.filters import EKF, Madgwick, Mahony
        import ahrs.filters as af
    except ImportError:
        af = None
    if af is not None:
        m = Madgwick(q0=q0, **tuned.get("madgwick", {}))
        st = {"q": q0.copy()}

        def madgwick(i, f=m, s=st):
            s["q"] = f.updateIMU(s["q"], gyro[i], accel[i], dt=dts[i])
        steppers["madgwick"] = madgwick

        h = Mahony(q0=q0, **tuned.get("mahony", {}))
        st2 = {"q": q0.copy()}

        def mahony(i, f=h, s=st2):
            s["q"] = f.updateIMU(s["q"], gyro[i], accel[i], dt=dts[i])
        steppers["mahony"] = mahony

        p = {"var_gyr": 0.3 ** 2, "var_acc": 0.5 ** 2, "P0": P0_VAR, **tuned.get("ekf", {})}
        e = EKF(q0=q0, frame="NED", var_gyr=p["var_gyr"], var_acc=p["var_acc"],
                P=np.eye(4) * p["P0"])
        st3 = {"q": q0.copy()}

        def ekf(i, f=e, s=st3):
            s["q"] = f.update(s["q"], gyro[i], accel[i], dt=dts[i])
        steppers["ekf"] = ekf

        if hasattr(af, "UKF"):
            p = {"q_var": 1e-4, "r_var": 1e-2, "P0": P0_VAR, **tuned.get("ahrs_ukf", {})}
            u = af.UKF(q0=q0, P=np.eye(4) * p["P0"],
                       process_noise_covariance=np.eye(4) * p["q_var"],
                       measurement_noise_covariance=np.eye(3) * p["r_var"])
            acc_n = accel / np.linalg.norm(accel, axis=1, keepdims=True)
            st4 = {"q": q0.copy()}

            def ahrs_ukf(i, f=u, s=st4):
                s["q"] = f.update(s["q"], gyro[i], acc_n[i], dt=dts[i])
            steppers["ahrs_ukf"] = ahrs_ukf
    try:
        import imufusion  # noqa: F401
    except ImportError:
        imufusion = None
    if imufusion is not None:
        p = tuned.get("imufusion", {"gain": 0.5, "accel_rejection": 0.0})
        a = _fusion(p["gain"], p["accel_rejection"], float(np.median(dts[1:])))
        a.skip_startup()
        a.set_quaternion(q0)
        g_dps = np.ascontiguousarray(np.degrees(gyro))
        a_g = np.ascontiguousarray(accel / GRAVITY)

        def fusion(i, f=a):
            f.set_sample_period(float(dts[i]))
            f.update_no_magnetometer(g_dps[i], a_g[i])
        steppers["imufusion"] = fusion
    return steppers


# ---- 9-D (with a magnetometer) -------------------------------------------------------------
#: body→ENU = Rz(+90°) ⊗ body→NWU (NWU's x, magnetic north, is ENU's +y).
Q_NWU_TO_ENU = np.array([math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)])


def _qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def _qconj(q):
    return np.asarray(q, dtype=float) * np.array([1.0, -1.0, -1.0, -1.0])


def initial_attitude_9d(accel0, mag0) -> np.ndarray:
    """Body→ENU start attitude (magnetic north along +y) from one accelerometer and one
    magnetometer sample (TRIAD: up from the accelerometer, north from the field's
    horizontal part)."""
    up = np.asarray(accel0, dtype=float)
    up = up / np.linalg.norm(up)
    m = np.asarray(mag0, dtype=float)
    east = np.cross(m, up)
    east /= np.linalg.norm(east)
    north = np.cross(up, east)
    r = np.stack([east, north, up])          # rows: world axes in the body → R_world←body
    t = np.trace(r)
    if t > 0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = np.array([0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s,
                      (r[1, 0] - r[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        q = np.empty(4)
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def run_vqf9(ts, accel, gyro, mag, q0, tauAcc=3.0, tauMag=9.0, magDistRejectionEnabled=True):
    """VQF 9D (``quat9D``, ENU), its C++ batch update at the median sample time; the field
    in µT (it uses directions and relative norms only). It initialises itself, ``q0``
    unused."""
    from vqf import VQF

    dts = np.diff(ts)
    ts_ = float(np.median(dts)) if dts.size else 0.01
    f = VQF(ts_, tauAcc=float(tauAcc), tauMag=float(tauMag),
            magDistRejectionEnabled=bool(magDistRejectionEnabled))
    out = f.updateBatch(np.ascontiguousarray(gyro, dtype=np.float64),
                        np.ascontiguousarray(accel, dtype=np.float64),
                        np.ascontiguousarray(np.asarray(mag, dtype=np.float64) * 1e6))
    return np.asarray(out["quat9D"])


def run_madgwick_marg(ts, accel, gyro, mag, q0, gain=0.041):
    """ahrs ``Madgwick.updateMARG`` per sample with the real dt; its NWU output turned into
    ENU (see the module text); the field in µT (it normalises it)."""
    from ahrs.filters import Madgwick

    f = Madgwick(gain=float(gain))
    dts = _dts(ts)
    m = np.ascontiguousarray(np.asarray(mag, dtype=np.float64) * 1e6)
    out = np.empty((len(ts), 4))
    q = _qmul(_qconj(Q_NWU_TO_ENU), np.asarray(q0, dtype=float))
    out[0] = q
    for i in range(1, len(ts)):
        q = out[i] = f.updateMARG(q, gyro[i], accel[i], m[i], dt=dts[i])
    return _qmul(Q_NWU_TO_ENU, out)


def _fusion9(gain: float, accel_rejection: float, mag_rejection: float, dt0: float):
    import imufusion

    a = imufusion.Ahrs()
    s = imufusion.AhrsSettings(
        sample_rate=1.0 / dt0, gain=float(gain), gyroscope_range=0.0,
        acceleration_rejection=float(accel_rejection), magnetic_rejection=float(mag_rejection),
        rejection_timeout=5.0 if (accel_rejection > 0 or mag_rejection > 0) else 0.0)
    s.convention = imufusion.CONVENTION_ENU       # the keyword is ignored (module text)
    a.set_settings(s)
    return a


def run_imufusion9(ts, accel, gyro, mag, q0, gain=0.5, accel_rejection=0.0,
                   mag_rejection=0.0):
    """imufusion ``Ahrs.update`` with the magnetometer (gyro °/s, accel g, field µT),
    ENU convention, per-sample period."""
    dts = _dts(ts)
    a = _fusion9(gain, accel_rejection, mag_rejection, float(np.median(dts[1:])))
    a.skip_startup()
    a.set_quaternion(np.asarray(q0, dtype=float))
    g_dps = np.ascontiguousarray(np.degrees(gyro))
    a_g = np.ascontiguousarray(accel / GRAVITY)
    m = np.ascontiguousarray(np.asarray(mag, dtype=np.float64) * 1e6)
    out = np.empty((len(ts), 4))
    out[0] = q0
    for i in range(1, len(ts)):
        a.set_sample_period(float(dts[i]))
        a.update(g_dps[i], a_g[i], m[i])
        out[i] = a.get_quaternion()
    return out


def available_peers_9d() -> list["Peer"]:
    """The 9-D peers whose libraries import."""
    peers = []
    try:
        import vqf  # noqa: F401
        d = {"tauAcc": 3.0, "tauMag": 9.0}
        peers.append(Peer(
            "vqf9", "VQF 9D", run_vqf9, d,
            _with_default(_product(tauAcc=(1.0, 3.0, 8.0), tauMag=(3.0, 9.0, 20.0, 60.0)), d),
            _product(tauAcc=(3.0,), tauMag=(9.0, 20.0)), weight=0.1,
            note="magnetic disturbance rejection on (library default), fixed rate = "
                 "median dt"))
    except ImportError:
        pass
    try:
        import ahrs.filters  # noqa: F401
        d = {"gain": 0.041}
        peers.append(Peer(
            "madgwick_marg", "ahrs Madgwick MARG", run_madgwick_marg, d,
            _with_default(_product(gain=(0.01, 0.02, 0.041, 0.08, 0.15)), d),
            _product(gain=(0.01, 0.041)), weight=3.0,
            note="`updateMARG`, NWU output turned into ENU"))
    except ImportError:
        pass
    try:
        import imufusion  # noqa: F401
        d = {"gain": 0.5, "accel_rejection": 0.0, "mag_rejection": 0.0}
        peers.append(Peer(
            "imufusion9", "imufusion 9D", run_imufusion9, d,
            _with_default(_product(gain=(0.1, 0.25, 0.5, 1.0, 2.0), accel_rejection=(0.0, 10.0),
                                   mag_rejection=(0.0, 10.0, 20.0, 40.0)), d),
            _product(gain=(0.5,), accel_rejection=(0.0, 10.0), mag_rejection=(0.0, 10.0)),
            weight=0.3, floors=("accel_rejection", "mag_rejection"),
            note="`update` with the magnetometer, convention ENU; rejections in degrees "
                 "(0: off), rejection_timeout 5 s"))
    except ImportError:
        pass
    return peers


def make_steppers_9d(ts, accel, gyro, mag, q0, tuned: dict[str, dict]) -> dict[str, Callable[[int], None]]:
    """``{key: step(i)}`` for the 9-D peers (one library update per call, as the adapters;
    ``mag`` tesla)."""
    dts = _dts(ts)
    m = np.ascontiguousarray(np.asarray(mag, dtype=np.float64) * 1e6)
    steppers: dict[str, Callable[[int], None]] = {}
    try:
        from ahrs.filters import Madgwick
    except ImportError:
        Madgwick = None
    if Madgwick is not None:
        f = Madgwick(**tuned.get("madgwick_marg", {"gain": 0.041}))
        st = {"q": _qmul(_qconj(Q_NWU_TO_ENU), np.asarray(q0, dtype=float))}

        def marg(i, f=f, s=st):
            s["q"] = f.updateMARG(s["q"], gyro[i], accel[i], m[i], dt=dts[i])
        steppers["madgwick_marg"] = marg
    try:
        import imufusion  # noqa: F401
    except ImportError:
        imufusion = None
    if imufusion is not None:
        p = {"gain": 0.5, "accel_rejection": 0.0, "mag_rejection": 0.0,
             **tuned.get("imufusion9", {})}
        a = _fusion9(p["gain"], p["accel_rejection"], p["mag_rejection"],
                     float(np.median(dts[1:])))
        a.skip_startup()
        a.set_quaternion(np.asarray(q0, dtype=float))
        g_dps = np.ascontiguousarray(np.degrees(gyro))
        a_g = np.ascontiguousarray(accel / GRAVITY)

        def fusion9(i, f=a):
            f.set_sample_period(float(dts[i]))
            f.update(g_dps[i], a_g[i], m[i])
        steppers["imufusion9"] = fusion9
    return steppers
