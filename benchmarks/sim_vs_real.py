#!/usr/bin/env python3
"""Simulated against real on the same motion: every BROAD trial's optical track replayed
through the simulator's IMU model, filtered like the real recording, scored the same way.

Prints markdown tables (``--write-docs PATH`` writes them between
``<!-- BEGIN SIM VS REAL -->`` and ``<!-- END SIM VS REAL -->``; ``--json FILE`` every
figure). Nothing here asserts anything about timing.

For each trial of ``../shared/data/broad`` (``--broad DIR``):

real
    The recording, filtered by ours at the generic defaults (``FilterParams()``) and by VQF
    at its best ``tauAcc`` over the real trials (grid of ``_tuning.VQF_TAUS``), scored by
    BROAD's metric: inclination RMSE over ``movement`` (``evaluation.broad_metrics``).
sim
    The trial's optical track (``opt_quat``, ``opt_pos``) replayed
    (``core.sim.track.trajectory_from_track``, default smoothing) through ``sample_imu``
    with the BROAD-like sensor model ``aktos`` at the trial's rate and Berlin's gravity,
    seeds ``--seeds`` (default 1 2 3), scored against the replay's own orientation on the
    same samples as the real trial: the simulator as it is.
+ geometry
    The same sensor model with what separates the real IMU from its truth (measured on the
    real trial): the fixed rotation ρ between the gyro's axes and the truth's (the
    antisymmetric part of ``real_vs_sim.fit_gyro_errors``' ``A``: the IMU is mounted as
    ``q_track ⊗ exp(−ρ)``), the truth's time offset from the same fit, and the lever arm
    from the tracked point to the accelerometer with the accelerometer bias (a least-squares
    fit of ``f_real − f_replay = ω×(ω×r) + ω̇×r + b`` over the movement, 30 ms low-pass);
    scored against the recorded optical truth, as the real recording is (so the truth's
    own noise and lost samples count the same way).
+ sensor
    And the trial's own sensor errors instead of random draws: the gyro bias (the initial
    rest's mean at rest, the fit's ``b`` in motion: they differ), the gyro's scale and
    cross-axis errors (the symmetric part of ``A − I``), the accelerometer bias against the
    optical vertical (the initial rest's at rest, the fit's above in motion), which also
    holds what the accelerometer's own scale and cross-axis errors do to gravity (they are
    not identifiable on their own here, and are left out); noise, bias instability and
    quantisation stay the model's.

Reported per trial and per motion class: real and simulated RMSE of ours and of VQF, the
ratio sim / real (the target: within 20 %), ours / VQF on both; and a replay check: how
close the replayed rate and specific force are to the real gyro and accelerometer, and the
gyro fit of real_vs_sim run on the simulated recording against the real one's.

    .venv/bin/python benchmarks/sim_vs_real.py [--broad DIR] [--seeds 1 2 3] [--jobs 2]
        [--trials 03,07] [--write-docs docs/simulator.md] [--json out/sim_vs_real.json]

BROAD: D. Laidig, M. Caruso, A. Cereatti, T. Seel, *BROAD — A Benchmark for Robust Inertial
Orientation Estimation*, Data 6(7), 2021, doi:10.3390/data6070072, CC BY 4.0.

Units: SI inside (s, m, rad/s, m/s²); errors in degrees. Quaternions body→world,
scalar-first (BROAD's truth: IMU → ENU).
"""
from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import resource
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

import peers as peerlib  # noqa: E402
from _tuning import VQF_TAUS  # noqa: E402
from bench_real import BROAD_SOURCE, md_table, write_docs, write_json  # noqa: E402
from real_vs_sim import fit_gyro_errors  # noqa: E402

from ukf_orientation.core import quaternion as quat  # noqa: E402
from ukf_orientation.core.data import broad  # noqa: E402
from ukf_orientation.core.data.evaluation import broad_metrics  # noqa: E402
from ukf_orientation.core.filter.params import FilterParams  # noqa: E402
from ukf_orientation.core.filter.ukf import estimate, initial_attitude  # noqa: E402
from ukf_orientation.core.sim.sensors import SensorSpec, sample_imu, sensor  # noqa: E402
from ukf_orientation.core.sim.track import trajectory_from_track  # noqa: E402

__all__ = ["main", "trial_geometry", "replay", "rest_angle", "rest_to_motion", "TIERS"]

BEGIN = "<!-- BEGIN SIM VS REAL -->"
END = "<!-- END SIM VS REAL -->"
MODEL = "aktos"
TIERS = ("sim", "geometry", "sensor")
TIER_HEAD = {"sim": "sim", "geometry": "+ geometry", "sensor": "+ sensor"}
TARGET = 0.2                      # |sim / real − 1| within 20 %
LOWPASS_S = 0.03                  # the accelerometer fit's Gaussian low-pass (s)
MOTION_BIAS_BLEND_S = 0.5         # rest ↔ motion gyro bias blend (s, Gaussian σ)

#: A noiseless IMU (the true interval-mean rate and specific force), for the fits.
IDEAL = SensorSpec("ideal", "no errors", 285.714, 0.0, 0.0, 0.0, 0.0, 100.0, 0.0,
                   0.0, 0.0, 0.0, 0.0, 1000.0, 0.0, lever_arm=(0.0, 0.0, 0.0), jitter=0.0)

_TRIALS: dict[str, broad.BroadTrial] = {}       # filled before the worker pools fork
_GEOM: dict[str, dict] = {}


def _cpu() -> float:
    a, b = (resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def _pool_map(fn, tasks, jobs):
    if jobs <= 1 or len(tasks) <= 1:
        return [fn(t) for t in tasks]
    with mp.get_context("fork").Pool(jobs) as pool:
        return list(pool.imap_unordered(fn, tasks))


def _incl(q, truth, mask) -> float:
    return broad_metrics(q, truth, mask).inclination


# ---- the real recordings ---------------------------------------------------------------------
def _real_task(label):
    t = _TRIALS[label]
    c0 = time.process_time()
    res = {"ours": _incl(estimate(t.ts, t.accel, t.gyro, None, FilterParams()), t.quat,
                         t.movement)}
    q0 = initial_attitude(t.accel[0])
    res["vqf"] = {tau: _incl(peerlib.run_vqf(t.ts, t.accel, t.gyro, q0, tauAcc=tau), t.quat,
                             t.movement) for tau in VQF_TAUS}
    res["cpu_s"] = time.process_time() - c0
    return label, res


# ---- what separates the real IMU from its truth ----------------------------------------------
def replay(trial: broad.BroadTrial, **kw):
    """The trial's optical track as a trajectory (``trajectory_from_track``, defaults but
    for ``kw``), its initial rest the trial's."""
    rest = float(trial.ts[trial.first_rest().stop - 1]) if trial.movement.any() else None
    return trajectory_from_track(trial.ts, trial.quat, trial.pos, rest=rest, **kw)


def _lowpass(x: np.ndarray, fs: float) -> np.ndarray:
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(x, LOWPASS_S * fs, axis=0, mode="nearest")


def _cross(v: np.ndarray) -> np.ndarray:
    z = np.zeros(len(v))
    return np.stack([np.stack([z, -v[:, 2], v[:, 1]], -1), np.stack([v[:, 2], z, -v[:, 0]], -1),
                     np.stack([-v[:, 1], v[:, 0], z], -1)], 1)


def _usable(trial) -> np.ndarray:
    """Movement samples at least 0.1 s from any lost truth sample (orientation or position)."""
    lost = ~trial.truth_valid | ~np.isfinite(trial.pos).all(axis=1)
    near = np.convolve(lost.astype(float), np.ones(2 * int(0.1 * trial.fs) + 1), "same") > 0
    return trial.movement & ~near


def trial_geometry(trial: broad.BroadTrial) -> dict:
    """The real trial's IMU against its truth: ``real_vs_sim.fit_gyro_errors`` (A, b, the
    time offset, the rest bias; ρ the antisymmetric part of A − I, S its symmetric part),
    the mounting ``exp(−ρ)``, then the lever arm r (m, IMU axes) and the accelerometer bias
    b_a (m/s²) of ``f_real − f_replay = ω×(ω×r) + ω̇×r + b_a`` over the usable movement,
    and the accelerometer's bias against the mounted optical vertical at the initial
    rest."""
    fit = fit_gyro_errors(trial)
    M = fit["A"] - np.eye(3)
    S, K = 0.5 * (M + M.T), 0.5 * (M - M.T)
    rho = np.array([K[2, 1], K[0, 2], K[1, 0]])
    mounting = quat.from_rotvec(-rho)
    traj = replay(trial, mounting=mounting, time_shift=fit["offset_s"])
    rec = sample_imu(traj, replace(IDEAL, rate_hz=trial.fs), seed=0,
                     gravity=broad.BERLIN_GRAVITY)
    if len(rec) != len(trial):
        raise SystemExit(f"{trial.label}: the replay has {len(rec)} samples, the trial "
                         f"{len(trial)}")
    use = _usable(trial)
    fs = trial.fs
    d = _lowpass(trial.accel - rec.force_true, fs)
    w = _lowpass(rec.rate_true, fs)
    wd = np.gradient(w, 1.0 / fs, axis=0)
    W, Wd = _cross(w), _cross(wd)
    X = np.concatenate([W @ W + Wd, np.broadcast_to(np.eye(3), W.shape)], 2)[use].reshape(-1, 6)
    y = d[use].reshape(-1)
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    bias_only = np.linalg.lstsq(X[:, 3:], y, rcond=None)[0]
    rms = lambda v: float(np.sqrt(np.mean(np.square(v))))  # noqa: E731
    # how close the replay is to the real IMU, full band, over the usable movement
    rest_bias = fit["rest_bias"]
    gyro_res = np.linalg.norm(trial.gyro - rest_bias - rec.rate_true, axis=1)[use]
    g = np.array([0.0, 0.0, broad.BERLIN_GRAVITY])
    a_real = np.linalg.norm(quat.rotate(rec.orientation, trial.accel) - g, axis=1)[use]
    a_sim = np.linalg.norm(quat.rotate(rec.orientation, rec.force_true) - g, axis=1)[use]
    idx = _rest_samples(trial)
    # at rest against the mounted frame, as the fit in motion is
    accel_rest_bias = (trial.accel[idx] - quat.rotate_inverse(
        quat.multiply(trial.quat[idx], mounting), g)).mean(axis=0) if idx.size >= 10 \
        else coef[3:]
    return {"A": fit["A"], "b": fit["b"], "offset_s": fit["offset_s"], "rho": rho,
            "accel_rest_bias": accel_rest_bias,
            "S": S, "mounting": mounting, "rest_bias": rest_bias,
            "lever_arm": coef[:3], "accel_bias": coef[3:],
            "accel_fit_rms": {"none": rms(y), "bias": rms(y - X[:, 3:] @ bias_only),
                              "lever_and_bias": rms(y - X @ coef)},
            "gyro_residual_dps": math.degrees(rms(gyro_res)),
            "rate_rms_dps": math.degrees(rms(np.linalg.norm(trial.gyro[use], axis=1))),
            "a_rms_real": rms(a_real), "a_rms_replay": rms(a_sim),
            "rest_angle": rest_angle(trial, trial.accel),
            "residual_dps": math.degrees(fit["residual_rad"]) / fit["window_s"]}


def rest_angle(trial: broad.BroadTrial, accel: np.ndarray) -> float:
    """Degrees between the mean accelerometer over the initial rest (1 s trimmed at each
    end, samples with truth) and the optical vertical ``Rᵀ ẑ`` there: a floor under any
    inclination error scored against this truth."""
    idx = _rest_samples(trial)
    if idx.size < 10:
        return float("nan")
    up = quat.rotate_inverse(trial.quat[idx], np.array([0.0, 0.0, 1.0])).mean(axis=0)
    m = accel[idx].mean(axis=0)
    c = np.dot(m, up) / (np.linalg.norm(m) * np.linalg.norm(up))
    return math.degrees(math.acos(min(1.0, max(-1.0, float(c)))))


def _geometry_task(label):
    c0 = time.process_time()
    g = trial_geometry(_TRIALS[label])
    g["cpu_s"] = time.process_time() - c0
    return label, g


# ---- the simulated recordings ----------------------------------------------------------------
def rest_to_motion(trial: broad.BroadTrial, at_rest: np.ndarray,
                   in_motion: np.ndarray) -> np.ndarray:
    """``(N, 3)``: ``at_rest`` while the body rests, ``in_motion`` while it moves
    (``movement``), blended over ``MOTION_BIAS_BLEND_S`` (Gaussian) at each edge. The real
    biases as the fits see them: the gyro's during the movement differs from its rests' by
    up to 0.27 °/s on an axis (the rests before, between and after agree within 0.01 °/s),
    and the accelerometer's apparent bias against the optical vertical in motion differs
    from the rest's (there it also holds what its scale and cross-axis errors do to gravity
    in the attitudes of the movement)."""
    from scipy.ndimage import gaussian_filter1d

    env = gaussian_filter1d(trial.movement.astype(float), MOTION_BIAS_BLEND_S * trial.fs,
                            mode="nearest")
    return at_rest + env[:, None] * (in_motion - at_rest)


def _rest_samples(trial: broad.BroadTrial) -> np.ndarray:
    """Indices of the initial rest, 1 s trimmed at each end, with truth."""
    a, b = trial.rest_phases()[0]
    k = int(trial.fs)
    idx = np.arange(a + k, max(a + k, b - k))
    return idx[trial.truth_valid[idx]]


def _recordings(trial, geom, seed):
    """``{tier: (ts, accel, gyro, truth)}`` for one seed (see the module text)."""
    spec = sensor(MODEL, trial.fs)
    plain = sample_imu(replay(trial), replace(spec, lever_arm=(0.0, 0.0, 0.0)), seed=seed,
                       gravity=broad.BERLIN_GRAVITY)
    traj = replay(trial, mounting=geom["mounting"], time_shift=geom["offset_s"])
    arm = tuple(float(v) for v in geom["lever_arm"])
    moved = sample_imu(traj, replace(spec, lever_arm=arm), seed=seed,
                       gravity=broad.BERLIN_GRAVITY)
    own = replace(spec, lever_arm=arm, gyro_bias_std=0.0, gyro_scale_std=0.0,
                  gyro_misalignment_std=0.0, accel_bias_std=0.0, accel_scale_std=0.0,
                  accel_misalignment_std=0.0)
    mine = sample_imu(traj, own, seed=seed, gravity=broad.BERLIN_GRAVITY)
    gyro = mine.gyro + mine.rate_true @ geom["S"].T + rest_to_motion(
        trial, geom["rest_bias"], geom["b"])
    accel = mine.accel + rest_to_motion(trial, geom["accel_rest_bias"], geom["accel_bias"])
    return {"sim": (plain.ts, plain.accel, plain.gyro, plain.orientation),
            "geometry": (moved.ts, moved.accel, moved.gyro, trial.quat),
            "sensor": (mine.ts, accel, gyro, trial.quat)}


def _sim_task(task):
    label, seed, tau, check = task
    trial, geom = _TRIALS[label], _GEOM[label]
    c0 = time.process_time()
    mask = trial.movement & trial.truth_valid
    res = {}
    for tier, (ts, accel, gyro, truth) in _recordings(trial, geom, seed).items():
        if len(ts) != len(trial):
            raise SystemExit(f"{label}: {len(ts)} simulated samples, {len(trial)} real")
        q0 = initial_attitude(accel[0])
        res[tier] = {
            "ours": _incl(estimate(ts, accel, gyro, None, FilterParams()), truth, mask),
            "vqf": _incl(peerlib.run_vqf(ts, accel, gyro, q0, tauAcc=tau), truth, mask)}
        if check and tier != "sim":
            res.setdefault("check", {})[f"rest_angle_{tier}"] = rest_angle(trial, accel)
        if check and tier == "sensor":
            f = fit_gyro_errors(replace(trial, gyro=gyro, accel=accel))
            M = f["A"] - np.eye(3)
            K = 0.5 * (M - M.T)
            res["check"].update({"rho": [K[2, 1], K[0, 2], K[1, 0]], "offset_s": f["offset_s"],
                                 "residual_dps": math.degrees(f["residual_rad"])
                                 / f["window_s"]})
    res["cpu_s"] = time.process_time() - c0
    return (label, seed), res


# ---- tables ----------------------------------------------------------------------------------
def _f(v, d=2):
    return "—" if v is None or not math.isfinite(v) else f"{v:.{d}f}"


def _ratio_cell(r):
    if not math.isfinite(r):
        return "—"
    return f"**{r:.2f}**" if abs(r - 1.0) <= TARGET else f"{r:.2f}"


def _rows(groups, real, sim):
    """One row per group (label → trial labels): real and simulated means, ratios."""
    rows = []
    for name, labs in groups:
        def m(fn):
            return float(np.mean([fn(x) for x in labs]))
        r_o, r_v = m(lambda x: real[x]["ours"]), m(lambda x: real[x]["vqf"])
        s_o = {k: m(lambda x: sim[x][k]["ours"]) for k in TIERS}
        s_v = {k: m(lambda x: sim[x][k]["vqf"]) for k in TIERS}
        rows.append([name, _f(r_o)] + [_f(s_o[k]) for k in TIERS]
                    + [_ratio_cell(s_o[k] / r_o) for k in TIERS]
                    + [_f(r_v)] + [_f(s_v[k]) for k in TIERS]
                    + [_ratio_cell(s_v[k] / r_v) for k in TIERS]
                    + [_f(r_o / r_v)] + [_f(s_o[k] / s_v[k]) for k in TIERS])
    return rows


def _header(first):
    t = [TIER_HEAD[k] for k in TIERS]
    return ([first, "ours real"] + [f"ours {h}" for h in t] + [f"{h} / real" for h in t]
            + ["VQF real"] + [f"VQF {h}" for h in t] + [f"{h} / real" for h in t]
            + ["ours/VQF real"] + [f"ours/VQF {h}" for h in t])


def _check_rows(trials, geom, checks):
    rows = []
    for t in trials:
        g = geom[t.label]
        c = checks.get(t.label)
        rho_sim = (f"{math.degrees(np.linalg.norm(c['rho'])):.2f}" if c else "—")
        rows.append([
            t.label, f"{g['rate_rms_dps']:.0f}", f"{g['gyro_residual_dps']:.1f}",
            f"{g['a_rms_real']:.2f}", f"{g['a_rms_replay']:.2f}",
            f"{math.degrees(np.linalg.norm(g['rho'])):.2f} → {rho_sim}",
            f"{1e3 * g['offset_s']:+.2f} → " + (f"{1e3 * c['offset_s']:+.2f}" if c else "—"),
            f"{g['residual_dps']:.2f} → " + (f"{c['residual_dps']:.2f}" if c else "—"),
            "/".join(f"{1e3 * v:.1f}" for v in g["lever_arm"]),
            "/".join(f"{v:+.3f}" for v in g["accel_bias"]),
            f"{g['accel_fit_rms']['none']:.3f} → {g['accel_fit_rms']['bias']:.3f} → "
            f"{g['accel_fit_rms']['lever_and_bias']:.3f}",
            "/".join(f"{math.degrees(v):+.2f}" for v in g["rest_bias"]),
            "/".join(f"{math.degrees(v - w):+.2f}" for v, w in zip(g["b"], g["rest_bias"])),
            f"{g['rest_angle']:.2f} → " + (f"{c['rest_angle_geometry']:.2f} / "
                                            f"{c['rest_angle_sensor']:.2f}" if c else "—")])
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--broad", default=str(REPO.parent / "shared" / "data" / "broad"),
                    help="folder of the BROAD NN_name.npz trials")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3],
                    help="sensor seeds of the simulated recordings")
    ap.add_argument("--trials", help="comma-separated trial numbers (default: all)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes")
    ap.add_argument("--json", metavar="FILE", default=str(REPO / "out" / "sim_vs_real.json"))
    ap.add_argument("--write-docs", metavar="PATH",
                    help=f"write the tables between {BEGIN} and its END marker into PATH")
    args = ap.parse_args(argv)
    t_wall, c_start = time.perf_counter(), _cpu()
    folder = Path(args.broad)
    if not folder.is_dir():
        print(f"_No BROAD trials at {folder} (give the folder with --broad DIR): nothing "
              f"to compare._")
        return 0
    trials = broad.load_trials(folder)
    if args.trials:
        want = {int(x) for x in args.trials.split(",") if x.strip()}
        trials = [t for t in trials if t.number in want]
        if not trials:
            ap.error(f"no trial numbered {args.trials} in {folder}")
    _TRIALS.update({t.label: t for t in trials})
    labels = [t.label for t in trials]
    estimate(trials[0].ts[:5], trials[0].accel[:5], trials[0].gyro[:5])       # compile once
    timing = {}

    c0 = _cpu()
    real_raw = dict(_pool_map(_real_task, labels, args.jobs))
    tau = min(VQF_TAUS, key=lambda x: np.mean([real_raw[lab]["vqf"][x] for lab in labels]))
    real = {lab: {"ours": r["ours"], "vqf": r["vqf"][tau]} for lab, r in real_raw.items()}
    timing["real"] = _cpu() - c0
    print(f"_(real: {len(labels)} trials, VQF's best tauAcc {tau:g}, "
          f"{timing['real']:.0f} s CPU)_", file=sys.stderr, flush=True)

    c0 = _cpu()
    _GEOM.update(dict(_pool_map(_geometry_task, labels, args.jobs)))
    timing["geometry"] = _cpu() - c0
    print(f"_(geometry fits: {timing['geometry']:.0f} s CPU)_", file=sys.stderr, flush=True)

    c0 = _cpu()
    tasks = [(lab, sd, tau, sd == args.seeds[0]) for lab in labels for sd in args.seeds]
    sim_raw = dict(_pool_map(_sim_task, tasks, args.jobs))
    timing["sim"] = _cpu() - c0
    sim = {lab: {k: {who: float(np.mean([sim_raw[(lab, sd)][k][who] for sd in args.seeds]))
                     for who in ("ours", "vqf")} for k in TIERS} for lab in labels}
    spread = {lab: {k: {who: [sim_raw[(lab, sd)][k][who] for sd in args.seeds]
                        for who in ("ours", "vqf")} for k in TIERS} for lab in labels}
    checks = {lab: sim_raw[(lab, args.seeds[0])].get("check") for lab in labels}

    classes: dict[str, list[str]] = {}
    for t in trials:
        classes.setdefault(t.motion_class, []).append(t.label)
    trial_rows = _rows([(t.label, [t.label]) for t in trials], real, sim)
    mean_row = _rows([(f"**mean, {len(labels)} trials**", labels)], real, sim)
    class_rows = _rows([(f"{c} ({len(v)})", v) for c, v in classes.items()], real, sim)
    align = "l" + "r" * 18
    def class_ratio(who, k, labs):
        return np.mean([sim[x][k][who] for x in labs]) / np.mean([real[x][who] for x in labs])

    def target_line(who, name):
        parts = []
        for k in TIERS:
            off = [f"{c} {class_ratio(who, k, v):.2f}" for c, v in classes.items()
                   if abs(class_ratio(who, k, v) - 1) > TARGET]
            parts.append(f"{TIER_HEAD[k]} {len(classes) - len(off)} of {len(classes)}"
                         + (f" (not: {', '.join(off)})" if off else ""))
        return f"{name}: " + "; ".join(parts)
    sd_ours = {k: float(np.mean([np.std(spread[lab][k]["ours"]) for lab in labels]))
               for k in TIERS}
    spec = sensor(MODEL)
    timing["total_cpu"] = _cpu() - c_start
    timing["wall"] = time.perf_counter() - t_wall

    text = "\n".join([
        "### Figures (`benchmarks/sim_vs_real.py`)", "",
        f"Each BROAD trial's optical track replayed (`core/sim/track.py`, default smoothing: "
        f"orientation 4 ms, position 12 ms) through `sample_imu` with the `{MODEL}` model "
        f"({spec.description}) at the trial's rate and Berlin's gravity, seeds "
        f"{', '.join(map(str, args.seeds))}; the real and every simulated recording "
        f"filtered by ours at the generic defaults (`FilterParams()`) and by VQF at its best "
        f"`tauAcc` over the real trials ({tau:g}), scored by BROAD's metric (inclination "
        f"RMSE over `movement`, degrees). Columns: **sim** — the replay scored against "
        f"itself (the simulator as it is); **+ geometry** — with what the real trial shows "
        f"between its IMU and its truth (the gyro's axes turned by ρ from the truth's, the "
        f"truth's time offset, the lever arm from the tracked point to the accelerometer), "
        f"scored against the recorded optical truth as the real one is; **+ sensor** — and "
        f"the trial's own sensor errors instead of random draws: the gyro bias at rest and "
        f"in motion, the gyro scale and cross-axis errors, the accelerometer bias against "
        f"the optical vertical. Ratios sim / real in bold where within "
        f"{100 * TARGET:.0f} %. Mean over seeds; the seeds' own spread of ours is "
        + ", ".join(f"{TIER_HEAD[k]} ±{sd_ours[k]:.3f}°" for k in TIERS) + " (sd, mean "
        "over trials).", "",
        md_table(_header("trial"), trial_rows + mean_row, align), "",
        "Per motion class (mean over its trials):", "",
        md_table(_header("motion class (trials)"), class_rows + mean_row, align), "",
        f"Motion classes within {100 * TARGET:.0f} % (sim / real), "
        + target_line("ours", "ours") + ". " + target_line("vqf", "VQF") + ".", "",
        "#### The replay against the real IMU", "",
        "Over the movement at least 0.1 s from lost truth: the real rate RMS and how far the "
        "real gyro (less its rest bias) is from the replayed rate (full band: the optical "
        "orientation's noise differentiated and what the smoothing removes); the motion "
        "acceleration |R f − g ẑ| of the real accelerometer and of the replay (what the "
        "optical position cannot resolve — taps, impacts, tremor above ~10 Hz — is missing "
        "from the replay); the gyro fit of `real_vs_sim.py` (misalignment |ρ|, truth time "
        "offset, residual per 0.1 s window) on the real recording → on the '+ sensor' "
        f"replay (seed {args.seeds[0]}); the lever arm r (mm, IMU x/y/z) and accelerometer "
        "bias b (m/s²) fitted to the real accelerometer, with the RMS per axis of "
        "`f_real − f_replay` (30 ms low-pass) before → with b → with r and b; the gyro "
        "bias of the initial rest and how much the fit's bias in motion differs from it "
        "(°/s); the angle between the accelerometer and the optical vertical over the "
        "initial rest (°), real → '+ geometry' / '+ sensor' replay.", "",
        md_table(["trial", "ω RMS °/s", "gyro − replay °/s", "a RMS real", "a RMS replay",
                  "|ρ| ° real → sim", "offset ms", "fit residual °/s", "r mm", "b m/s²",
                  "f_real − f_replay m/s²", "gyro rest bias °/s", "motion − rest °/s",
                  "rest: accel to optical vertical °"],
                 _check_rows(trials, _GEOM, checks), "l" + "r" * 13), "",
        f"_CPU: {timing['total_cpu']:.0f} s in all (real recordings {timing['real']:.0f} s, "
        f"fits {timing['geometry']:.0f} s, {len(tasks)} simulated trials × 3 variants × 2 "
        f"filters {timing['sim']:.0f} s), {timing['wall']:.0f} s wall, {args.jobs} "
        f"process(es)._", "",
        f"_{BROAD_SOURCE}._",
    ])
    print(text)
    if args.write_docs:
        write_docs(args.write_docs, text, BEGIN, END)
        print(f"\n(written to {args.write_docs} between {BEGIN} and {END})")
    if args.json:
        out = {"tau_acc": tau, "seeds": args.seeds, "real": real, "real_vqf_by_tau": {
            lab: r["vqf"] for lab, r in real_raw.items()}, "sim": sim, "sim_runs": {
            f"{lab}/{sd}": r for (lab, sd), r in sim_raw.items()},
            "geometry": _GEOM, "classes": classes, "timing_s": timing, "markdown": text}
        write_json(args.json, out)
        print(f"(JSON written to {args.json})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
