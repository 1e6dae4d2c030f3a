#!/usr/bin/env python3
"""Real against simulated: how the BROAD and ESE650 sensors and motions compare with the
simulator's sensor models and motion classes.

Prints markdown tables (``--write-docs PATH`` also writes them between
``<!-- BEGIN REAL VS SIM -->`` and ``<!-- END REAL VS SIM -->``; ``--json FILE`` every
figure). Sections (``--sections``; default all):

allan    Overlapping Allan deviation (numpy, no allantools) of the gyro and accelerometer
         per axis over the rests: BROAD's whole initial rest (26–48 s before ``movement``),
         the ESE650 sets' first 2.4–5 s (datasheet calibration + rest biases, as
         ``bench_filter.py``), and the same length of rest recorded by each simulated
         sensor model. White-noise density N (the −½-slope line at τ = 1 s), the flat
         minimum (bias instability B = σ_min / 0.664, and its τ), rate random walk K (the
         +½-slope line, σ = K √(τ/3)) where a rise is visible; beside the numbers of
         ``core/sim/sensors.py``.
gyro     The gyro during motion against BROAD's optical truth: per trial, on ~0.1 s windows
         of relative rotation (the truth's ``q(t)ᶜ ⊗ q(t + T)`` against the integrated
         gyro), ``φ_gyro = A φ_true + b T`` by least squares (two passes, windows with a
         residual above 5× the median dropped) at the truth time offset that fits best;
         ``A − I`` split into its symmetric part (scale on the diagonal, cross-axis off
         it) and its antisymmetric part (a rotation between the gyro's and the truth's
         axes).
accel    The accelerometer at rest against the truth: per rest phase the norm against
         Berlin's gravity (9.8128 m/s²) and the angle between the measured and the optical
         vertical; per-axis bias and scale ``a = (1 + s) g u_true + b`` over the rest phases
         (per trial with breaks, and pooled over every trial).
motion   Per trial and per motion class, over the ``movement`` samples with truth: the true
         velocity (``opt_pos``, Savitzky–Golay derivative), the motion acceleration
         ``|R f − g ẑ|`` (truth R, measured f), ``|ω|``, the ratio of RMS velocity to RMS
         acceleration (a time scale) and the accelerometer samples at saturation
         (≥ 155 m/s² on an axis); the same for the simulator's motion classes
         (``core/sim/motions.py`` through ``sample_imu``: the true interval-mean rate and
         specific force) at one seed.
rests    "Rests that are not quite rest": within the ``movement == False`` phases after the
         first (the breaks and the final rest), and in the initial rest (the start of a
         trial), the rate with the initial rest's mean removed, the change of the specific
         force and the truth's rotation.

Units: SI inside; printed in °/s, m/s, m/s², ms and % where said. Quaternions body→world,
scalar-first (BROAD's truth: IMU → ENU).

    .venv/bin/python benchmarks/real_vs_sim.py [--broad DIR] [--data-root DIR] [--seed 4]

BROAD: D. Laidig, M. Caruso, A. Cereatti, T. Seel, *BROAD — A Benchmark for Robust Inertial
Orientation Estimation*, Data 6(7), 2021, doi:10.3390/data6070072, CC BY 4.0.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

from bench_real import BROAD_SOURCE, md_table, write_docs, write_json  # noqa: E402

from ukf_orientation.core import quaternion as quat  # noqa: E402
from ukf_orientation.core.data import broad  # noqa: E402
from ukf_orientation.core.filter.params import FilterParams  # noqa: E402
from ukf_orientation.core.sim.motions import MOTIONS, motion  # noqa: E402
from ukf_orientation.core.sim.sensors import SENSORS, sample_imu, sensor  # noqa: E402

__all__ = ["allan_deviation", "noise_terms", "fit_gyro_errors", "main"]

SECTIONS = ("allan", "gyro", "accel", "motion", "rests")
BEGIN = "<!-- BEGIN REAL VS SIM -->"
END = "<!-- END REAL VS SIM -->"
G_BERLIN = broad.BERLIN_GRAVITY
G_STD = 9.80665
SATURATION = 155.0             # m/s² on an axis: the aktos-t's ±16 g is 156.9
DPS = 180.0 / math.pi
AXES = "xyz"


# ---- Allan deviation -------------------------------------------------------------------------
def allan_deviation(y: np.ndarray, fs: float, *, n_tau: int = 48,
                    max_fraction: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """Overlapping Allan deviation of a rate signal ``y`` ``(N, k)`` sampled at ``fs`` Hz:
    ``taus`` ``(M,)`` s (log-spaced cluster lengths up to ``max_fraction`` of the record)
    and ``adev`` ``(M, k)`` in ``y``'s unit. ``σ²(τ) = ⟨(θ_{i+2m} − 2θ_{i+m} + θ_i)²⟩ /
    (2τ²)`` with ``θ`` the integral of ``y`` and ``τ = m / fs``, averaged over every
    start ``i``."""
    y = np.asarray(y, dtype=np.float64)
    if y.ndim == 1:
        y = y[:, None]
    n = y.shape[0]
    theta = np.concatenate([np.zeros((1, y.shape[1])), np.cumsum(y - y.mean(0), axis=0)]) / fs
    m_max = max(1, int(n * max_fraction))
    ms = np.unique(np.round(np.logspace(0, math.log10(m_max), n_tau)).astype(int))
    adev = np.empty((ms.size, y.shape[1]))
    for j, m in enumerate(ms):
        d = theta[2 * m:] - 2.0 * theta[m:-m] + theta[:-2 * m]
        tau = m / fs
        adev[j] = np.sqrt(np.mean(d * d, axis=0) / (2.0 * tau * tau))
    return ms / fs, adev


def noise_terms(taus: np.ndarray, adev: np.ndarray, fs: float) -> dict:
    """Per column of ``adev``: white-noise density ``N`` (the −½-slope line through the
    short-τ points, read at τ = 1 s; unit of y·√s, e.g. rad/s/√Hz), the fitted log-log
    ``slope`` there, the flat minimum ``sigma_min`` at ``tau_min`` (``B`` = σ_min / 0.664,
    ``min_at_end`` when the curve still falls at the longest τ: then B is an upper bound)
    and the rate random walk ``K`` (σ = K √(τ/3) on the points beyond the minimum whose
    slope is above +0.3; None when no rise is visible)."""
    out = []
    for c in range(adev.shape[1]):
        s = adev[:, c]
        if not (s > 0).all():              # a quantised channel that never changes
            out.append({"N": None, "slope": None, "sigma_min": None, "tau_min": None,
                        "B": None, "min_at_end": False, "K": None,
                        "note": "constant over some cluster lengths (below the resolution)"})
            continue
        i_min = int(np.argmin(s))
        tau_min = float(taus[i_min])
        lo = 3.0 / fs
        hi = min(1.0, tau_min / 2.0)
        sel = (taus >= lo) & (taus <= hi)
        if sel.sum() < 3:
            sel = np.zeros_like(sel)
            sel[:min(5, taus.size)] = True
        lt, ls = np.log(taus[sel]), np.log(s[sel])
        n_white = float(np.exp(np.mean(ls + 0.5 * lt)))
        slope = float(np.polyfit(lt, ls, 1)[0]) if sel.sum() >= 2 else float("nan")
        k_rrw = None
        beyond = np.arange(taus.size) > i_min
        if beyond.sum() >= 3:
            lt2, ls2 = np.log(taus[beyond]), np.log(s[beyond])
            rise = float(np.polyfit(lt2, ls2, 1)[0])
            if rise > 0.3:
                k_rrw = float(np.median(s[beyond] * np.sqrt(3.0 / taus[beyond])))
        out.append({"N": n_white, "slope": slope, "sigma_min": float(s[i_min]),
                    "tau_min": tau_min, "B": float(s[i_min] / 0.664),
                    "min_at_end": bool(i_min >= taus.size - 2), "K": k_rrw})
    return out


def _sci(v) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{v:.2e}".replace("e-0", "e-").replace("e+0", "e")


def _terms_cells(terms: list[dict], key: str) -> list[str]:
    return [_sci(t[key]) + ("+" if key == "B" and t["min_at_end"] else "") for t in terms]


def quiet_stretch(trial, *, rate_tol: float = math.radians(0.3), force_tol: float = 0.2,
                  avg_s: float = 0.05, pad_s: float = 0.5) -> slice:
    """The longest stretch of the initial rest in which the ``avg_s`` averages of the gyro
    and the accelerometer stay within ``rate_tol`` (rad/s) and ``force_tol`` (m/s²) of the
    rest's median, ``pad_s`` kept clear of every excursion: the rest without the bumps of
    the start of a trial (the truth's markers being set up, a magnet attached)."""
    r = trial.first_rest()
    g, a = trial.gyro[r], trial.accel[r]
    n = max(1, int(round(avg_s * trial.fs)))
    if g.shape[0] <= n:
        return r
    wa = np.linalg.norm(_moving_average(g - np.median(g, 0), n), axis=1)
    fa = np.linalg.norm(_moving_average(a - np.median(a, 0), n), axis=1)
    bad_w = (wa > rate_tol) | (fa > force_tol)
    pad = int(round(pad_s * trial.fs))
    bad = np.convolve(bad_w.astype(float), np.ones(n + 2 * pad), "full")[pad:pad + g.shape[0]] > 0
    edges = np.flatnonzero(np.diff(np.concatenate([[1], bad.astype(np.int8), [1]])))
    runs = [(int(x), int(y)) for x, y in zip(edges[::2], edges[1::2])]
    if not runs:
        return slice(r.start, r.start)
    x, y = max(runs, key=lambda ab: ab[1] - ab[0])
    return slice(r.start + x, r.start + y)


def _allan_of(gyro, accel, fs):
    tg, ag = allan_deviation(gyro, fs)
    ta, aa = allan_deviation(accel, fs)
    return {"gyro": noise_terms(tg, ag, fs), "accel": noise_terms(ta, aa, fs),
            "taus": tg.tolist(), "adev_gyro": ag.tolist(), "adev_accel": aa.tolist(),
            "seconds": len(gyro) / fs}


def section_allan(trials, ese_sets, out) -> str:
    rows = {"gyro": [], "accel": []}
    res: dict = {"broad": {}, "ese650": {}, "sim": {}}
    res["broad_quiet"] = {}
    for t in trials:
        r = t.first_rest()
        res["broad"][t.label] = _allan_of(t.gyro[r], t.accel[r], t.fs)
        q = quiet_stretch(t)
        if (q.stop - q.start) / t.fs >= 5.0:
            res["broad_quiet"][t.label] = _allan_of(t.gyro[q], t.accel[q], t.fs)
            res["broad_quiet"][t.label]["from_s"] = q.start / t.fs
    for n, ts, acc, gyr in ese_sets:
        fs = 1.0 / float(np.median(np.diff(ts)))
        res["ese650"][n] = _allan_of(gyr, acc, fs)
        res["ese650"][n]["fs"] = fs
    rest_s = float(np.median([v["seconds"] for v in res["broad"].values()])) if trials else 40.0
    ese_s = float(np.median([v["seconds"] for v in res["ese650"].values()])) if ese_sets else 4.0
    for name, spec in SENSORS.items():
        dur = ese_s if name == "ese650" else rest_s
        rec = sample_imu(motion("slow", duration=dur + 2.5, seed=4, rest=dur), spec, seed=4)
        keep = rec.ts < dur - 0.05
        res["sim"][name] = _allan_of(rec.gyro[keep], rec.accel[keep], spec.rate_hz)
        res["sim"][name]["fs"] = spec.rate_hz

    def spread(vals):
        vals = np.asarray(vals, dtype=float)
        return f"{_sci(float(np.median(vals)))} ({_sci(vals.min())} – {_sci(vals.max())})"

    for sensor_ in ("gyro", "accel"):
        unit = "rad/s" if sensor_ == "gyro" else "m/s²"
        for src, label in (("broad", f"BROAD, {len(res['broad'])} whole initial rests"),
                           ("broad_quiet", f"BROAD, the longest quiet stretch of "
                                           f"{len(res['broad_quiet'])} initial rests"),
                           ("ese650", f"ESE650, {len(res['ese650'])} sets' first rest")):
            if not res[src]:
                continue
            per = list(res[src].values())
            cells = []
            for key in ("N", "B"):
                for ax in range(3):
                    vals = [p[sensor_][ax][key] for p in per if p[sensor_][ax][key] is not None]
                    flat = len(per) - len(vals)
                    cells.append((spread(vals) if vals else "—")
                                 + (f", {flat} below resolution" if flat else ""))
            k_cells = []
            for ax in range(3):
                ks = [p[sensor_][ax]["K"] for p in per if p[sensor_][ax]["K"] is not None]
                if ks:
                    k_cells.append(f"{AXES[ax]}: {len(ks)} of {len(per)}, median "
                                   f"{_sci(float(np.median(ks)))}")
            tm = [p[sensor_][ax]["tau_min"] for p in per for ax in range(3)
                  if p[sensor_][ax]["tau_min"] is not None]
            at_end = sum(p[sensor_][ax]["min_at_end"] for p in per for ax in range(3))
            where = f"{np.median(tm):.2g}"
            if at_end:
                where += f" ({at_end}/{3 * len(per)} at the end)"
            rows[sensor_].append([label, f"{np.median([p['seconds'] for p in per]):.1f}"]
                                 + cells + [where, "; ".join(k_cells) or "not visible"])
        for name, spec in SENSORS.items():
            p = res["sim"][name]
            nd = getattr(spec, f"{sensor_}_noise_density")
            walk = getattr(spec, f"{sensor_}_bias_walk")
            rows[sensor_].append(
                [f"sim `{name}` ({spec.rate_hz:g} Hz), datasheet", "—", _sci(nd), _sci(nd),
                 _sci(nd), "—", "—", "—", "—", f"K = {_sci(walk)}"])
            rows[sensor_].append(
                [f"sim `{name}`, its simulated rest", f"{p['seconds']:.1f}"]
                + _terms_cells(p[sensor_], "N") + _terms_cells(p[sensor_], "B")
                + [f"{np.median([a['tau_min'] for a in p[sensor_]]):.2g}",
                   ", ".join(_sci(a["K"]) for a in p[sensor_] if a["K"]) or "not visible"])
    # the curves at a few τ, pooled (mean Allan variance over the trials)
    curve_rows = []
    probe = (0.01, 0.1, 1.0, 5.0)
    for sensor_ in ("gyro", "accel"):
        for src, items in (("BROAD whole rests (mean AVAR)", list(res["broad"].values())),
                           ("BROAD quiet stretches (mean AVAR)",
                            list(res["broad_quiet"].values())),
                           *[(f"sim `{k}`", [v]) for k, v in res["sim"].items()]):
            if not items:
                continue
            cells = []
            for tau in probe:
                vals = []
                for it in items:
                    taus = np.asarray(it["taus"])
                    a = np.asarray(it[f"adev_{sensor_}"])
                    if tau <= taus[-1] * 1.001 and tau >= taus[0] * 0.999:
                        vals.append(np.array([np.interp(np.log(tau), np.log(taus),
                                                        a[:, c] ** 2) for c in range(3)]))
                cells.append("/".join(_sci(float(np.sqrt(v))) for v in np.mean(vals, 0))
                             if vals else "—")
            curve_rows.append([sensor_, src] + cells)
    head = ["source", "rest s", "N x", "N y", "N z", "B x", "B y", "B z", "τ of the minimum (s)",
            "K (x, y, z where a rise shows)"]
    text = "\n".join([
        "### Allan deviation at rest", "",
        "White-noise density N (gyro rad/s/√Hz, accelerometer m/s²/√Hz: the −½-slope line "
        "at τ = 1 s), bias instability B = σ_min / 0.664 (gyro rad/s, accelerometer m/s²; "
        "'+' where the curve still falls at the longest τ, a bound), rate random walk K "
        "(rad/s/√s, m/s²/√s) where the curve rises again. Real rows: median over the rests "
        "(min – max). 'Quiet stretch': the longest part of the initial rest whose 0.05 s "
        "averages stay within 0.3 °/s and 0.2 m/s² of the rest's median, 0.5 s clear of any "
        "excursion (at least 5 s; the whole rests hold the bumps of the start of a trial, "
        "see the rests below). The simulator's rows: its datasheet numbers and the same "
        "analysis of a rest of the same length it simulates (the model has white noise, a "
        "constant bias and a bias random walk of density K: no flicker floor).", "",
        "Gyro:", "", md_table(head, rows["gyro"], "lr" + "r" * 6 + "rl"), "",
        "Accelerometer:", "", md_table(head, rows["accel"], "lr" + "r" * 6 + "rl"), "",
        "Allan deviation at τ = " + ", ".join(f"{p:g}" for p in probe) + " s (x/y/z; BROAD: "
        "the mean Allan variance over the rests that reach τ):", "",
        md_table(["sensor", "source"] + [f"τ = {p:g} s" for p in probe], curve_rows,
                 "ll" + "r" * len(probe)),
    ])
    out["allan"] = res
    return text


# ---- the gyro during motion ------------------------------------------------------------------
def _integrate_windows(gyro, dt, starts, w):
    """Rotation vectors of the gyro integrated over samples ``start+1 … start+w``."""
    q = quat.identity((starts.size,))
    for j in range(1, w + 1):
        q = quat.multiply(q, quat.from_rotvec(gyro[starts + j] * dt))
    return quat.to_rotvec(q)


def _truth_windows(t, valid_ts, valid_q, starts, w, offset):
    ta = t[starts] + offset
    tb = t[starts + w] + offset
    qa = quat.interpolate(valid_ts, valid_q, ta)
    qb = quat.interpolate(valid_ts, valid_q, tb)
    return quat.to_rotvec(quat.multiply(quat.conjugate(qa), qb))


def _lstsq(phi_true, phi_gyro, T):
    x = np.hstack([phi_true, np.full((phi_true.shape[0], 1), T)])
    keep = np.ones(x.shape[0], bool)
    for _ in range(2):
        coef, *_ = np.linalg.lstsq(x[keep], phi_gyro[keep], rcond=None)
        r = np.linalg.norm(phi_gyro - x @ coef, axis=1)
        keep = r <= 5.0 * max(np.median(r), 1e-9)
    coef, *_ = np.linalg.lstsq(x[keep], phi_gyro[keep], rcond=None)
    r = np.linalg.norm(phi_gyro[keep] - x[keep] @ coef, axis=1)
    return coef.T, float(np.sqrt(np.mean(r * r))), int(keep.sum())


def fit_gyro_errors(trial, window_s: float = 0.1, max_offset_s: float = 0.03) -> dict:
    """``φ_gyro = A φ_true + b T`` over ~``window_s`` windows of the movement (see the
    module text) at the truth time offset (±``max_offset_s``, 1 ms grid, then a parabola)
    that minimises the residual. Returns A, b (rad/s), the offset (s: the truth read at
    t + offset matches the gyro, whose sample k is taken as the rate over
    (t_{k−1}, t_k]), the residual RMS (rad per window) and the window count."""
    fs, t = trial.fs, trial.ts
    w = max(2, int(round(window_s * fs)))
    n = len(trial)
    valid = trial.truth_valid
    starts = np.arange(2, n - w - 2, w)
    ok = (trial.movement[starts] & trial.movement[starts + w]
          & valid[starts - 2] & valid[starts + 2] & valid[starts + w - 2] & valid[starts + w + 2])
    starts = starts[ok]
    vts, vq = t[valid], trial.quat[valid]
    phi_g = _integrate_windows(trial.gyro, 1.0 / fs, starts, w)
    T = w / fs
    grid = np.arange(-max_offset_s, max_offset_s + 1e-9, 0.001)
    cost = []
    for off in grid:
        _, rms, _ = _lstsq(_truth_windows(t, vts, vq, starts, w, off), phi_g, T)
        cost.append(rms)
    cost = np.array(cost)
    i = int(np.argmin(cost))
    best = float(grid[i])
    if 0 < i < grid.size - 1:
        c0, c1, c2 = cost[i - 1:i + 2]
        den = c0 - 2 * c1 + c2
        if den > 0:
            best += 0.5 * (c0 - c2) / den * 0.001
    coef, rms, used = _lstsq(_truth_windows(t, vts, vq, starts, w, best), phi_g, T)
    A, b = coef[:, :3], coef[:, 3]
    rate = np.linalg.norm(phi_g, axis=1) / T
    return {"A": A, "b": b, "offset_s": best, "offset_at_edge": i in (0, grid.size - 1),
            "residual_rad": rms, "windows": used, "windows_total": int(starts.size),
            "window_s": T, "rate_rms": float(np.sqrt(np.mean(rate ** 2))),
            "rest_bias": trial.gyro[trial.first_rest()].mean(axis=0)}


def section_gyro(trials, out) -> str:
    rows, res = [], {}
    cols = {k: [] for k in ("sx", "sy", "sz", "cxy", "cxz", "cyz", "rot", "bias", "off")}
    for t in trials:
        f = fit_gyro_errors(t)
        M = f["A"] - np.eye(3)
        S = 0.5 * (M + M.T)
        K = 0.5 * (M - M.T)
        rho = np.array([K[2, 1], K[0, 2], K[1, 0]])
        d = {"scale_pct": (100 * np.diag(S)).tolist(),
             "cross_pct": {"xy": 100 * S[0, 1], "xz": 100 * S[0, 2], "yz": 100 * S[1, 2]},
             "misalignment_deg": (np.degrees(rho)).tolist(),
             "misalignment_norm_deg": float(np.degrees(np.linalg.norm(rho))),
             "bias_dps": (f["b"] * DPS).tolist(),
             "rest_bias_dps": (f["rest_bias"] * DPS).tolist(),
             "offset_ms": 1e3 * f["offset_s"], "offset_at_edge": f["offset_at_edge"],
             "residual_dps": float(np.degrees(f["residual_rad"]) / f["window_s"]),
             "windows": f["windows"], "windows_total": f["windows_total"],
             "rate_rms_dps": f["rate_rms"] * DPS, "A": f["A"].tolist()}
        res[t.label] = d
        for k, v in zip(("sx", "sy", "sz"), d["scale_pct"]):
            cols[k].append(v)
        for k in ("xy", "xz", "yz"):
            cols["c" + k].append(d["cross_pct"][k])
        cols["rot"].append(d["misalignment_norm_deg"])
        cols["off"].append(d["offset_ms"])
        rows.append([t.label, f"{d['rate_rms_dps']:.0f}"]
                    + [f"{v:+.2f}" for v in d["scale_pct"]]
                    + [f"{d['cross_pct'][k]:+.2f}" for k in ("xy", "xz", "yz")]
                    + ["/".join(f"{v:+.2f}" for v in d["misalignment_deg"])]
                    + ["/".join(f"{v:+.2f}" for v in d["bias_dps"])]
                    + ["/".join(f"{v:+.2f}" for v in d["rest_bias_dps"])]
                    + [f"{d['offset_ms']:+.1f}" + (" (edge)" if d["offset_at_edge"] else ""),
                       f"{d['residual_dps']:.2f}", f"{d['windows']}/{d['windows_total']}"])

    def ms(v):
        v = np.asarray(v)
        return f"{v.mean():+.2f} ± {v.std(ddof=1):.2f}" if v.size > 1 else f"{v.mean():+.2f}"

    rows.append(["**mean ± sd over trials**", ""]
                + [ms(cols[k]) for k in ("sx", "sy", "sz", "cxy", "cxz", "cyz")]
                + [f"|ρ| {np.mean(cols['rot']):.2f} ± {np.std(cols['rot'], ddof=1):.2f}",
                   "", "", ms(cols["off"]), "", ""])
    sim = ", ".join(f"`{k}` σ {100 * s.gyro_scale_std:.2g} %"
                    + (" + " + "/".join(f"{100 * o:+.1f}" for o in s.gyro_scale_offset) + " %"
                       if any(s.gyro_scale_offset) else "")
                    + f" (cross-axis σ {100 * s.gyro_misalignment_std:.2g} % per element)"
                    for k, s in SENSORS.items())
    text = "\n".join([
        "### The gyro during motion against the optical truth (BROAD)", "",
        "Per trial, `φ_gyro = A φ_true + b T` over 0.1 s windows of the movement (relative "
        "rotation of the truth against the integrated gyro, at the truth time offset that "
        "fits best: the truth read at t + offset against gyro samples taken as the mean "
        "rate over (t_{k−1}, t_k]; a negative offset means the truth leads, and a sensor "
        f"that reports the interval's mean rate needs −{500 / 285.714:.2f} ms, half a "
        "sample, for its stamps to be the interval's middle). `A − I`: symmetric part = "
        "scale error (diagonal) and cross-axis coupling (off-diagonal), in %; antisymmetric "
        "part = a rotation ρ between the gyro's and the truth's axes (degrees, x/y/z). Bias "
        "b during motion next to the mean gyro over the initial rest (°/s). Residual: RMS "
        "per window as a rate (°/s).", "",
        md_table(["trial", "rate RMS °/s", "scale x %", "scale y %", "scale z %", "cross xy %",
                  "cross xz %", "cross yz %", "ρ x/y/z °", "bias (motion) °/s",
                  "bias (rest) °/s", "truth offset ms", "residual °/s", "windows used"], rows,
                 "lr" + "r" * 12),
        "", f"The simulator's gyro scale errors: {sim}: independent off-diagonal elements, "
        "so half of each element's variance is the symmetric cross-axis part and half the "
        "rotation ρ.",
    ])
    out["gyro"] = res
    return text


# ---- the accelerometer at rest ---------------------------------------------------------------
def _rest_means(trial, trim_s: float = 1.0, min_s: float = 2.0):
    """Per rest phase (trimmed by ``trim_s`` at both ends): duration, mean accel, the
    truth's mean up vector in the body frame, the phase's range."""
    trim = int(round(trim_s * trial.fs))
    out = []
    for k, (a, b) in enumerate(trial.rest_phases()):
        a2, b2 = a + trim, b - trim
        if k == 0:
            a2 = a + int(round(0.5 * trial.fs))      # the start: trim half a second
        if (b2 - a2) / trial.fs < min_s:
            continue
        sl = slice(a2, b2)
        valid = trial.truth_valid[sl]
        if valid.mean() < 0.5:
            continue
        up = quat.rotate_inverse(trial.quat[sl][valid], np.array([0.0, 0.0, 1.0]))
        u = up.mean(axis=0)
        u /= np.linalg.norm(u)
        out.append({"phase": k, "start_s": a2 / trial.fs, "seconds": (b2 - a2) / trial.fs,
                    "accel": trial.accel[sl].mean(axis=0), "up": u})
    return out


def _fit_axes(f: np.ndarray, a: np.ndarray, min_span: float) -> list[dict | None]:
    """Per axis ``a_i = (1 + s_i) f_i + b_i`` by least squares over the rows of the
    expected ``f`` and measured ``a`` (m/s²); None where ``f_i`` spans less than
    ``min_span`` (the scale is then not identifiable)."""
    res = []
    for i in range(3):
        span = float(np.ptp(f[:, i])) if len(f) else 0.0
        if len(f) < 3 or span < min_span:
            res.append(None)
            continue
        x = np.stack([f[:, i], np.ones(len(f))], 1)
        (k, b), *_ = np.linalg.lstsq(x, a[:, i], rcond=None)
        r = a[:, i] - x @ np.array([k, b])
        res.append({"scale_pct": 100 * (k - 1), "bias": float(b), "span": span,
                    "residual": float(np.sqrt(np.mean(r * r))), "samples": int(len(f))})
    return res


def _quasi_static(trial, rate_tol=math.radians(10.0), acc_tol=0.5, sg_s=0.1):
    """Samples of the movement where the body turns slowly (0.1 s average of |ω| below
    ``rate_tol``) and the truth's position barely accelerates (|p̈| < ``acc_tol``): the
    expected specific force ``Rᵀ(p̈ + g ẑ)`` and the measured one there."""
    from scipy.signal import savgol_filter

    fs = trial.fs
    w = int(round(sg_s * fs)) | 1
    pos, lost = _fill_gaps(trial.pos, np.isfinite(trial.pos).all(axis=1), int(0.2 * fs))
    pdd = savgol_filter(pos, 2 * w + 1, 3, deriv=2, delta=1.0 / fs, axis=0)
    wavg = np.full(len(trial), np.inf)
    ma = np.linalg.norm(_moving_average(trial.gyro, w), axis=1)
    wavg[w // 2:w // 2 + ma.size] = ma
    near = np.convolve(lost.astype(float), np.ones(2 * w + 1), "same") > 0
    sel = (trial.movement & trial.truth_valid & ~near & (wavg < rate_tol)
           & (np.linalg.norm(pdd, axis=1) < acc_tol))
    f = quat.rotate_inverse(trial.quat[sel], pdd[sel] + np.array([0.0, 0.0, G_BERLIN]))
    return f, trial.accel[sel]


def section_accel(trials, out) -> str:
    rows, res, pooled = [], {}, []
    qs_rows, qs_f, qs_a = [], [], []
    for t in trials:
        ph = _rest_means(t)
        pooled += ph
        norms = [np.linalg.norm(p["accel"]) for p in ph]
        angles = [_angle(p["accel"], p["up"]) for p in ph]
        off = [p["accel"] - G_BERLIN * p["up"] for p in ph]
        tilt = max(math.degrees(math.acos(min(1.0, p["up"][2]))) for p in ph)
        f, a = _quasi_static(t)
        qs_f.append(f)
        qs_a.append(a)
        fit = _fit_axes(f, a, G_BERLIN)
        res[t.label] = {"phases": [{**p, "accel": p["accel"].tolist(), "up": p["up"].tolist(),
                                    "norm": float(n), "angle_deg": an,
                                    "offset": o.tolist()}
                                   for p, n, an, o in zip(ph, norms, angles, off)],
                        "quasi_static_fit": fit, "quasi_static_samples": int(len(f))}
        rows.append([t.label, str(len(ph)), f"{tilt:.1f}",
                     " ".join(f"{n - G_BERLIN:+.3f}" for n in norms),
                     " ".join(f"{an:.2f}" for an in angles),
                     " ".join("/".join(f"{v:+.3f}" for v in o[:2]) for o in off)])
        qs_rows.append([t.label, str(len(f))] + [
            "—" if x is None else f"{x['scale_pct']:+.2f} % / {x['bias']:+.3f} "
                                  f"(span {x['span'] / G_BERLIN:.1f} g)" for x in fit])
    norms = np.array([np.linalg.norm(p["accel"]) for p in pooled])
    angles = np.array([_angle(p["accel"], p["up"]) for p in pooled])
    ups = np.array([p["up"] for p in pooled])
    rows.append([f"**all {len(trials)} trials**", str(len(pooled)),
                 f"{math.degrees(math.acos(ups[:, 2].min())):.1f}",
                 f"mean {np.mean(norms - G_BERLIN):+.3f}, range {np.min(norms - G_BERLIN):+.3f} "
                 f"– {np.max(norms - G_BERLIN):+.3f}",
                 f"mean {angles.mean():.2f}, max {angles.max():.2f}", ""])
    fit_all = _fit_axes(np.concatenate(qs_f), np.concatenate(qs_a), G_BERLIN)
    qs_rows.append([f"**all {len(trials)} trials pooled**", str(sum(len(f) for f in qs_f))] + [
        "—" if x is None else f"{x['scale_pct']:+.2f} % / {x['bias']:+.3f} "
                              f"(span {x['span'] / G_BERLIN:.1f} g)" for x in fit_all])
    res["pooled"] = {"norm_minus_g_mean": float(np.mean(norms - G_BERLIN)),
                     "norm_minus_g_range": [float(np.min(norms - G_BERLIN)),
                                            float(np.max(norms - G_BERLIN))],
                     "angle_mean_deg": float(angles.mean()), "angle_max_deg": float(angles.max()),
                     "phases": len(pooled), "max_rest_tilt_deg":
                         float(math.degrees(math.acos(ups[:, 2].min()))),
                     "quasi_static_fit": fit_all}
    sim = ", ".join(f"`{k}` bias σ {s.accel_bias_std:.3g} m/s², scale σ "
                    f"{100 * s.accel_scale_std:.2g} %, cross-axis σ "
                    f"{100 * s.accel_misalignment_std:.2g} %" for k, s in SENSORS.items())
    text = "\n".join([
        "### The accelerometer against the truth (BROAD)", "",
        f"Per rest phase (≥ 2 s after trimming 1 s at each end, half a second at the "
        f"start): how far the truth's vertical is from the IMU's z axis (°), |a| − "
        f"{G_BERLIN} m/s² (Berlin's gravity), the angle (°) between the measured and the "
        f"optical vertical — a floor under any inclination error scored against this truth "
        f"— and the x/y readings minus what the truth's tilt predicts (m/s²: the x/y bias). "
        f"Every rest lies within a few degrees of level, so the rests cannot separate scale "
        f"from bias on any axis (on z, |a| − g is the sum of both).", "",
        md_table(["trial", "rest phases", "tilt of the rests °", "|a| − g per phase (m/s²)",
                  "angle to the optical vertical per phase (°)",
                  "x/y bias per phase (m/s²)"], rows, "lrrlll"),
        "",
        "Scale and bias per axis from the quasi-static samples of the movement (0.1 s "
        "average of |ω| < 10 °/s and |p̈| < 0.5 m/s²): `a = (1 + s) Rᵀ(p̈ + g ẑ) + b`, "
        "shown as `s / b (m/s²)` where the axis spans at least 1 g:", "",
        md_table(["trial", "samples", "x", "y", "z"], qs_rows, "lrlll"),
        "", f"The simulator's accelerometers: {sim}; it uses standard gravity "
        f"({G_STD} m/s², {1e3 * (G_BERLIN - G_STD):.2f} mm/s² below Berlin's) unless "
        f"`sample_imu` is given another (`gravity=`, as `sim_vs_real.py` does).",
    ])
    out["accel"] = res
    return text


def _angle(a, up) -> float:
    return math.degrees(math.acos(float(np.clip(np.dot(a / np.linalg.norm(a), up), -1, 1))))


# ---- motion statistics -----------------------------------------------------------------------
def _fill_gaps(x, valid, max_gap):
    """Linear interpolation over runs of invalid samples up to ``max_gap`` long; returns
    the filled array and the mask of samples still invalid."""
    x = x.copy()
    bad = ~valid
    idx = np.arange(len(x))
    if bad.any() and valid.sum() >= 2:
        for c in range(x.shape[1]):
            x[bad, c] = np.interp(idx[bad], idx[valid], x[valid, c])
    edges = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(np.int8), [0]])))
    still = np.zeros(len(x), bool)
    for a, b in zip(edges[::2], edges[1::2]):
        if b - a > max_gap:
            still[a:b] = True
    return x, still


def _motion_stats(fs, pos, pos_lost, q, q_lost, force, rate, scored, g, sg_s=0.1) -> dict:
    """The motion statistics of one record (see the module text): ``pos`` ``(N, 3)`` m
    (gaps filled; ``pos_lost`` where they were too long), ``q`` ``(N, 4)`` body→world
    (``q_lost`` where unknown), ``force`` the specific force and ``rate`` the body rate in
    the body frame, ``scored`` the samples to describe, ``g`` the gravity of the place.
    ``p̈`` is the Savitzky–Golay second derivative of ``pos`` over 2·``sg_s``; ``a_f`` is
    ``R f − g ẑ`` through exactly the same filter (applied to its double integral), so
    ``a_f − p̈`` compares the accelerometer with the position at the bandwidth the
    position's derivative keeps."""
    from scipy.signal import savgol_filter

    win = int(round(sg_s * fs)) | 1
    vel = savgol_filter(pos, win, 3, deriv=1, delta=1.0 / fs, axis=0)
    acc_p = savgol_filter(pos, 2 * win + 1, 3, deriv=2, delta=1.0 / fs, axis=0)
    a_lin = quat.rotate(q, force) - np.array([0.0, 0.0, g])
    a2 = np.cumsum(np.cumsum(a_lin, axis=0), axis=0) / (fs * fs)
    a_f = savgol_filter(a2, 2 * win + 1, 3, deriv=2, delta=1.0 / fs, axis=0)
    near_lost = np.convolve((pos_lost | q_lost).astype(float), np.ones(2 * win + 1),
                            "same") > 0
    use = scored & ~near_lost
    n = lambda x: np.linalg.norm(x[use], axis=1)  # noqa: E731
    rms = lambda x: float(np.sqrt(np.mean(x * x)))  # noqa: E731
    v, a, w = n(vel), n(a_lin), n(rate)
    return {"v_rms": rms(v), "v_max": float(v.max()), "a_rms": rms(a), "a_max": float(a.max()),
            "a_f_rms": rms(n(a_f)), "a_truth_rms": rms(n(acc_p)),
            "a_f_minus_truth_rms": rms(n(a_f - acc_p)),
            "w_rms_dps": rms(w) * DPS, "w_max_dps": float(w.max()) * DPS,
            "v_over_a_s": rms(v) / rms(a),
            "saturated": int((np.abs(force[scored]) >= SATURATION).any(axis=1).sum()),
            "samples": int(use.sum()), "seconds": float(use.sum() / fs)}


def broad_motion(trial) -> dict:
    """:func:`_motion_stats` of a BROAD trial over its movement samples with truth."""
    fs = trial.fs
    pos, lost = _fill_gaps(trial.pos, np.isfinite(trial.pos).all(axis=1), int(0.2 * fs))
    qv = trial.truth_valid
    q = quat.interpolate(trial.ts[qv], trial.quat[qv], trial.ts)
    return _motion_stats(fs, pos, lost, q, ~qv, trial.accel, trial.gyro,
                         trial.movement & qv, G_BERLIN)


def sim_motion(name: str, seed: int, duration: float = 60.0) -> dict:
    """:func:`_motion_stats` of a simulated motion class after its rest and fade-in: the
    true interval-mean rate and specific force of ``sample_imu`` (the ``calibrated`` model
    at 286 Hz, its lever arm) and the IMU's position on the trajectory."""
    spec = sensor("calibrated", 286.0)
    traj = motion(name, duration, seed=seed)
    rec = sample_imu(traj, spec, seed=seed)
    moving = rec.ts > traj.rest + 1.5
    pos = traj.position(rec.ts) + quat.rotate(rec.orientation, np.asarray(spec.lever_arm))
    none = np.zeros(len(rec.ts), bool)
    return _motion_stats(1.0 / float(np.median(np.diff(rec.ts))), pos, none,
                         rec.orientation, none, rec.force_true, rec.rate_true, moving, G_STD)


def _pool(stats: list[dict]) -> dict:
    """Pooled over trials: RMS weighted by samples, max of maxima, sums of counts."""
    n = np.array([s["samples"] for s in stats], float)

    def prms(k):
        return float(np.sqrt(np.sum(n * np.square([s[k] for s in stats])) / n.sum()))
    d = {"v_rms": prms("v_rms"), "v_max": max(s["v_max"] for s in stats),
         "a_rms": prms("a_rms"), "a_max": max(s["a_max"] for s in stats),
         "w_rms_dps": prms("w_rms_dps"), "w_max_dps": max(s["w_max_dps"] for s in stats),
         "saturated": sum(s["saturated"] for s in stats), "samples": int(n.sum()),
         "seconds": sum(s["seconds"] for s in stats)}
    d["v_over_a_s"] = d["v_rms"] / d["a_rms"]
    for k in ("a_f_rms", "a_truth_rms", "a_f_minus_truth_rms"):
        if all(k in s for s in stats):
            d[k] = prms(k)
    return d


def _motion_row(label, s) -> list[str]:
    opt = [f"{s[k]:.2f}" if k in s else "—"
           for k in ("a_f_rms", "a_truth_rms", "a_f_minus_truth_rms")]
    return [label, f"{s['seconds']:.0f}", f"{s['v_rms']:.3f}", f"{s['v_max']:.2f}",
            f"{s['a_rms']:.2f}", f"{s['a_max']:.1f}"] + opt + [
            f"{s['w_rms_dps']:.0f}", f"{s['w_max_dps']:.0f}", f"{s['v_over_a_s']:.3f}",
            str(s["saturated"])]


def section_motion(trials, seed, out) -> str:
    res = {"broad": {}, "broad_classes": {}, "sim": {}}
    rows = []
    for t in trials:
        res["broad"][t.label] = broad_motion(t)
        rows.append(_motion_row(t.label, res["broad"][t.label]))
    classes: dict[str, list[str]] = {}
    for t in trials:
        classes.setdefault(t.motion_class, []).append(t.label)
    crows = []
    for c, labs in classes.items():
        res["broad_classes"][c] = _pool([res["broad"][x] for x in labs])
        crows.append(_motion_row(f"BROAD {c} ({len(labs)})", res["broad_classes"][c]))
    for m in MOTIONS:
        res["sim"][m] = sim_motion(m, seed)
        crows.append(_motion_row(f"sim {m}", res["sim"][m]))
    head = ["", "s", "v RMS m/s", "v max", "a RMS m/s²", "a max", "a_f RMS", "p̈ RMS",
            "a_f − p̈ RMS", "ω RMS °/s", "ω max", "v/a RMS s", "saturated"]
    p = FilterParams()
    text = "\n".join([
        "### Real and simulated motion", "",
        "Over the movement samples with truth: true velocity (`opt_pos`, Savitzky–Golay "
        "derivative over 0.1 s), motion acceleration a = |R f − g ẑ| (truth R, measured f, "
        f"g = {G_BERLIN}); p̈: the position's Savitzky–Golay second derivative over 0.2 s, "
        "and a_f the same filter applied to R f − g ẑ (the accelerometer at the bandwidth "
        "the optical position allows; a_f − p̈ is their disagreement there); |ω|; RMS "
        "velocity / RMS acceleration (a time scale); accelerometer samples at saturation "
        f"(≥ {SATURATION:g} m/s² on an axis). Per BROAD trial:", "",
        md_table(["trial"] + head[1:], rows, "l" + "r" * 12), "",
        f"Per motion class, BROAD (pooled over its trials) beside the simulator's classes "
        f"(seed {seed}, 60 s, after the initial rest and fade-in; the true interval-mean "
        f"rate and specific force of `sample_imu`, IMU at the `calibrated` model's lever "
        f"arm):", "",
        md_table(["class"] + head[1:], crows, "l" + "r" * 12), "",
        f"The filter's velocity model for comparison: `velocity_std` {p.velocity_std:g} "
        f"m/s, `velocity_time` {p.velocity_time:g} s, `velocity_decay_time` "
        f"{p.velocity_decay_time:g} s, `lever_arm` {p.lever_arm:g} m.",
    ])
    out["motion"] = res
    return text


# ---- rests that are not quite rest -----------------------------------------------------------
def _moving_average(x, n):
    n = max(1, int(n))
    c = np.cumsum(np.concatenate([np.zeros((1,) + x.shape[1:]), x]), axis=0)
    return (c[n:] - c[:-n]) / n


def _rest_stats(trial, a, b, bias, avg_s=0.05):
    sl = slice(a, b)
    w = trial.gyro[sl] - bias
    acc = trial.accel[sl]
    n_avg = int(round(avg_s * trial.fs))
    w_avg = np.linalg.norm(_moving_average(w, n_avg), axis=1) if b - a > n_avg else np.zeros(1)
    da = np.linalg.norm(acc - acc.mean(axis=0), axis=1)
    da_avg = (np.linalg.norm(_moving_average(acc - acc.mean(axis=0), n_avg), axis=1)
              if b - a > n_avg else np.zeros(1))
    valid = trial.truth_valid[sl]
    rot = float("nan")
    if valid.sum() >= 2:
        qv = trial.quat[sl][valid]
        rot = float(np.degrees(quat.angle_between(qv, qv[qv.shape[0] // 2]).max()))
    return {"start_s": a / trial.fs, "seconds": (b - a) / trial.fs,
            "rate_rms_dps": float(np.sqrt(np.mean(np.sum(w * w, 1)))) * DPS,
            "rate_avg_max_dps": float(w_avg.max()) * DPS,
            "force_change_rms": float(np.sqrt(np.mean(da * da))),
            "force_change_avg_max": float(da_avg.max()),
            "truth_rotation_max_deg": rot,
            "truth_lost_fraction": float(1.0 - valid.mean())}


def section_rests(trials, out) -> str:
    res, rows = {}, []
    p = FilterParams()
    for t in trials:
        phases = t.rest_phases()
        first = phases[0]
        bias = t.gyro[first[0]:first[1]].mean(axis=0)
        items = []
        for k, (a, b) in enumerate(phases):
            s = _rest_stats(t, a, b, bias)
            s["kind"] = "start" if k == 0 else ("end" if b == len(t) else "break")
            items.append(s)
            rows.append([t.label if k == 0 else "", s["kind"], f"{s['start_s']:.1f}",
                         f"{s['seconds']:.1f}", f"{s['rate_rms_dps']:.3f}",
                         f"{s['rate_avg_max_dps']:.3f}", f"{s['force_change_rms']:.3f}",
                         f"{s['force_change_avg_max']:.3f}",
                         "—" if not math.isfinite(s["truth_rotation_max_deg"])
                         else f"{s['truth_rotation_max_deg']:.2f}",
                         f"{100 * s['truth_lost_fraction']:.0f}"])
        t_valid = float(t.ts[np.argmax(t.truth_valid)]) if t.truth_valid.any() else float("nan")
        res[t.label] = {"phases": items, "rest_bias_dps": (bias * DPS).tolist(),
                        "truth_first_valid_s": t_valid}
    starts = [res[t.label]["truth_first_valid_s"] for t in trials]
    text = "\n".join([
        "### Rests that are not quite rest (BROAD)", "",
        "Every `movement == False` phase: the start (the initial rest), the breaks, the end. "
        "Rate: |gyro − the initial rest's mean| (°/s), RMS and the largest 0.05 s average; "
        "specific-force change: |a − the phase's mean| (m/s²), RMS and the largest 0.05 s "
        "average; the truth's largest rotation from the phase's middle (°); the share of the "
        f"phase without truth. The filter's rest detector for scale: `rest_gyro_threshold` "
        f"{p.rest_gyro_threshold:g} rad/s = {p.rest_gyro_threshold * DPS:.3f} °/s, "
        f"`rest_accel_threshold` {p.rest_accel_threshold:g} m/s² over "
        f"`rest_detect_time` {p.rest_detect_time:g} s, for `rest_min_time` "
        f"{p.rest_min_time:g} s.", "",
        md_table(["trial", "phase", "from s", "s", "rate RMS °/s", "rate 0.05 s max",
                  "force change RMS", "force 0.05 s max", "truth rotation °", "no truth %"],
                 rows, "ll" + "r" * 8), "",
        "The truth becomes valid " + ", ".join(f"{s:.1f}" for s in starts)
        + " s after the start of each trial.",
    ])
    out["rests"] = res
    return text


# ---- main ------------------------------------------------------------------------------------
def _ese650_rests(root: Path):
    from ukf_orientation.core.data.calibration import Calibration, detect_rest
    from ukf_orientation.core.data.datasets import find_sets

    out = []
    for s in find_sets(root):
        imu = s.imu()
        cal = Calibration.from_rest(imu.counts, imu.ts)
        n = detect_rest(imu.counts, imu.ts)
        if n < 50:
            continue
        accel, gyro, _ = cal.apply(imu.counts)
        out.append((s.number, imu.ts[:n], accel[:n], gyro[:n]))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--broad", default=str(REPO.parent / "shared" / "data" / "broad"),
                    help="folder of the BROAD NN_name.npz trials")
    ap.add_argument("--data-root", default=str(REPO.parent / "shared" / "data" / "ese650"),
                    help="ESE650 data root (the Allan section uses its first rests)")
    ap.add_argument("--seed", type=int, default=4, help="seed of the simulated motions")
    ap.add_argument("--sections", default=",".join(SECTIONS))
    ap.add_argument("--json", metavar="FILE", default=str(REPO / "out" / "real_vs_sim.json"))
    ap.add_argument("--write-docs", metavar="PATH",
                    help=f"write the tables between {BEGIN} and its END marker into PATH")
    args = ap.parse_args(argv)
    sections = [s.strip() for s in args.sections.split(",") if s.strip()]
    bad = [s for s in sections if s not in SECTIONS]
    if bad:
        ap.error(f"unknown section(s) {', '.join(bad)}; choose from {', '.join(SECTIONS)}")
    t0 = time.perf_counter()
    folder = Path(args.broad)
    trials = broad.load_trials(folder) if folder.is_dir() else []
    if not trials:
        print(f"_No BROAD trials at {folder}: the BROAD figures are skipped._\n")
    root = Path(args.data_root)
    ese = _ese650_rests(root) if (root / "imu").is_dir() and "allan" in sections else []
    out: dict = {"broad": str(folder), "seed": args.seed, "timing_s": {}}
    parts = ["## Real against simulated sensors and motions (`benchmarks/real_vs_sim.py`)"]
    for name, fn in (("allan", lambda: section_allan(trials, ese, out)),
                     ("gyro", lambda: section_gyro(trials, out)),
                     ("accel", lambda: section_accel(trials, out)),
                     ("motion", lambda: section_motion(trials, args.seed, out)),
                     ("rests", lambda: section_rests(trials, out))):
        if name not in sections or (not trials and name != "allan"):
            continue
        ts = time.perf_counter()
        text = fn()
        out["timing_s"][name] = time.perf_counter() - ts
        print(text + "\n", flush=True)
        parts.append(text)
    if trials:
        parts.append(f"_{BROAD_SOURCE}._")
    doc = "\n\n".join(parts)
    out["markdown"] = doc
    out["total_s"] = time.perf_counter() - t0
    print(f"_{BROAD_SOURCE}._\n")
    print(f"_Total {out['total_s']:.0f} s: "
          + ", ".join(f"{k} {v:.0f} s" for k, v in out["timing_s"].items()) + "._")
    if args.write_docs:
        write_docs(args.write_docs, doc, BEGIN, END)
        print(f"\n(written to {args.write_docs} between {BEGIN} and {END})")
    if args.json:
        write_json(args.json, out)
        print(f"(JSON written to {args.json})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
