#!/usr/bin/env python3
"""Benchmark the orientation UKF against standard filters on simulated IMUs.

Every run: one sensor model (``core.sim.sensors.SENSORS``: consumer MEMS with its gyro bias
not removed, a calibrated industrial unit, the ESE650-like 10-bit board, a tactical-grade
unit) at one rate, one motion class (``core.sim.motions.MOTIONS``: slow and fast rotation,
rotation with translation, tapping, vibration, rests) and one seed; the metric is the
inclination RMSE (the angle between the true and the estimated vertical, degrees, the
whole run). Nothing here asserts anything about timing.

Ours runs at its defaults (``FilterParams()``; on the ESE650-like board also with the
``ese650`` profile, the product's setting for that board), chosen on seeds 1–3; the runs
here use seeds 4–6 (``--quick``: seed 4, 20 s runs). Each peer — VQF, ahrs Madgwick,
Mahony and EKF, imufusion — is tuned by a small grid over its main gains *per sensor
model* (its best mean over the very runs it is scored on). Ours was tuned on other seeds
of the same models and motion classes: tuned to this simulator, not to these runs.

Sections (``--sections``; default all):

accuracy  per model: ours and every peer; ours / VQF's mean, the worst single run of ours
          against VQF in the same run, runs above 2× VQF, the largest RMSE of ours.
rates     ours on the same motions and sensors at 50, 100, 286 and 1000 Hz.
honesty   normalised estimation error squared (NEES / 3) of the attitude with the filter
          configured from the sensor's datasheet (``filter_params_for``) and at defaults.
scale     the gyro-scale state's cost on sensors without scale error (defaults with and
          without the state).
bias      time for the gyro bias to come within 0.05 °/s of a ±1 °/s truth.

    .venv/bin/python benchmarks/bench_sim.py [--quick] [--jobs 2] [--json FILE]
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import peers as peerlib  # noqa: E402

from ukf_orientation.core.data.evaluation import attitude_nees, tilt_angle  # noqa: E402
from ukf_orientation.core.sim.motions import MOTIONS, motion  # noqa: E402
from ukf_orientation.core.filter.profiles import profile_params  # noqa: E402
from ukf_orientation.core.sim.sensors import filter_params_for, sample_imu, sensor  # noqa: E402
from ukf_orientation.core.filter.ukf import OrientationUKF, estimate, initial_attitude  # noqa: E402
from ukf_orientation.core.filter.params import FilterParams  # noqa: E402

SECTIONS = ("accuracy", "rates", "honesty", "scale", "bias")
MODELS = {"consumer": (100.0, 286.0, 1000.0), "calibrated": (100.0, 286.0, 1000.0),
          "ese650": (100.0,), "tactical": (286.0, 1000.0)}
PEER_KEYS = ("vqf", "madgwick", "mahony", "ekf", "imufusion")
SIM_GRIDS = {
    "madgwick": peerlib._product(gain=(0.01, 0.033, 0.1, 0.3, 1.0)),
    "mahony": peerlib._product(k_P=(0.5, 1.0, 4.0), k_I=(1e-6, 0.05)),
    "ekf": peerlib._product(var_gyr=(0.3 ** 2,), var_acc=(0.03, 0.1, 0.25, 1.0)),
}

# Filled in the parent before the worker pool forks: {(model, rate, motion, seed): rec}.
_RECS: dict = {}


def incl(q, q_true) -> float:
    return float(np.degrees(np.sqrt(np.mean(tilt_angle(q, q_true) ** 2))))


def make_runs(models, seeds, duration):
    keys = []
    for model, rates in models.items():
        for rate in rates:
            for m in MOTIONS:
                for sd in seeds:
                    r = sample_imu(motion(m, duration, seed=sd), sensor(model, rate), seed=sd)
                    _RECS[(model, rate, m, sd)] = r
                    keys.append((model, rate, m, sd))
    return keys


def _ours(profile: str | None):
    return FilterParams() if profile is None else profile_params(profile)


def _task(task):
    """Worker: one filter setting over every run of one sensor model."""
    who, params, model = task
    t0 = time.perf_counter()
    out = {}
    for key, r in _RECS.items():
        if key[0] != model:
            continue
        if who.startswith("ours"):
            q = estimate(r.ts, r.accel, r.gyro, None, _ours(params.get("profile")))
        else:
            q = PEERS[who].run(r.ts, r.accel, r.gyro, initial_attitude(r.accel[0]), **params)
        out[key] = incl(q, r.orientation)
    return who, params, model, out, time.perf_counter() - t0


def run_tasks(tasks, jobs):
    weight = {k: p.weight for k, p in PEERS.items()}
    tasks = sorted(tasks, key=lambda t: -weight.get(t[0], 0.1) * len(MODELS[t[2]]))
    if jobs <= 1:
        return [_task(t) for t in tasks]
    with mp.get_context("fork").Pool(jobs) as pool:
        return list(pool.imap_unordered(_task, tasks))


PEERS: dict = {}


def md(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|"]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


# ---- sections ----------------------------------------------------------------------------
def section_accuracy(args, keys, out):
    grid = "quick_grid" if args.quick else "grid"
    tasks = []
    for model in MODELS:
        tasks.append(("ours", {}, model))
        if model == "ese650":
            tasks.append(("ours_profile", {"profile": "ese650"}, model))
        for k in PEER_KEYS:
            if k in PEERS:
                tasks += [(k, g, model) for g in getattr(PEERS[k], grid)]
    t0 = time.perf_counter()
    results = run_tasks(tasks, args.jobs)
    wall = time.perf_counter() - t0
    best = {}
    for who, params, model, per, _ in results:
        mean = float(np.mean(list(per.values())))
        if (who, model) not in best or mean < best[(who, model)][0]:
            best[(who, model)] = (mean, params, per)
    rows, doc = [], {}
    for model in MODELS:
        vq = best.get(("vqf", model))
        for who in ["ours"] + (["ours_profile"] if model == "ese650" else []):
            mean, _, per = best[(who, model)]
            cells = [model + ("" if who == "ours" else " (ese650 profile)"),
                     f"{', '.join(f'{r:g}' for r in MODELS[model])}", f"**{mean:.3f}**"]
            for k in PEER_KEYS:
                cells.append(f"{best[(k, model)][0]:.3f}" if (k, model) in best else "—")
            if vq:
                ratio = mean / vq[0]
                worst = max(per[k] / vq[2][k] for k in per)
                over = sum(per[k] > 2 * vq[2][k] for k in per)
                cells += [f"**{ratio:.2f}**", f"{worst:.2f}", str(over)]
            else:
                cells += ["—", "—", "—"]
            cells.append(f"{max(per.values()):.2f}")
            rows.append(cells)
            doc[f"{model}:{who}"] = {
                "mean": mean, "vs_vqf": mean / vq[0] if vq else None,
                "worst_run_vs_vqf": max(per[k] / vq[2][k] for k in per) if vq else None,
                "max": max(per.values()), "runs": len(per)}
    labels = [PEERS[k].label for k in PEER_KEYS if k in PEERS]
    header = ["sensor model", "rates (Hz)", "ours"] + labels + \
             ["ours / VQF", "worst run / VQF", "runs > 2× VQF", "ours max"]
    print("## Accuracy — inclination RMSE (degrees), mean over motions × seeds × rates\n")
    print(md(header, rows) + "\n")
    tuned = []
    for model in MODELS:
        for k in PEER_KEYS:
            if (k, model) in best:
                tuned.append(f"{PEERS[k].label} on {model}: {peerlib.format_params(best[(k, model)][1])}")
    print("Peers at their best grid point per model: " + "; ".join(tuned) + ".\n")
    # per motion class, ours / VQF
    mrows = []
    for model in MODELS:
        vq = best.get(("vqf", model))
        who = "ours_profile" if model == "ese650" else "ours"
        per = best[(who, model)][2]
        cells = [model + (" (profile)" if model == "ese650" else "")]
        for m in MOTIONS:
            ks = [k for k in per if k[2] == m]
            o = np.mean([per[k] for k in ks])
            cells.append(f"{o:.3f} ({o / np.mean([vq[2][k] for k in ks]):.2f})" if vq else f"{o:.3f}")
        mrows.append(cells)
    print("Ours per motion class (ratio to VQF in the same runs):\n")
    print(md(["sensor model"] + list(MOTIONS), mrows) + "\n")
    print(f"_{len(tasks)} filter settings over {len(keys)} runs: {wall:.0f} s wall, "
          f"{args.jobs} worker(s)._\n")
    out["accuracy"] = {"models": doc, "peers_best": {
        f"{k}:{m}": {"mean": v[0], "params": v[1]} for (k, m), v in best.items()},
        "wall_s": wall}


def section_rates(args, out):
    rows = []
    res = {}
    for model in ("calibrated", "consumer"):
        for m in MOTIONS:
            if m == "vibration":
                continue        # above the lower rates' Nyquist: aliasing, not the filter
            errs = []
            for hz in (50.0, 100.0, 286.0, 1000.0):
                e = []
                for sd in args.seeds:        # the same motions and sensors at every rate
                    r = sample_imu(motion(m, args.duration, seed=sd), sensor(model, hz), seed=sd)
                    e.append(incl(estimate(r.ts, r.accel, r.gyro), r.orientation))
                errs.append(float(np.mean(e)))
            res[f"{model}:{m}"] = errs
            rows.append([model, m] + [f"{e:.3f}" for e in errs] + [f"{max(errs) / min(errs):.2f}"])
    print("## The same defaults at 50, 100, 286 and 1000 Hz (inclination RMSE, degrees, mean "
          f"over seeds {', '.join(map(str, args.seeds))})\n")
    print(md(["sensor", "motion", "50 Hz", "100 Hz", "286 Hz", "1000 Hz", "max / min"], rows))
    means = np.mean(list(res.values()), axis=0)
    print(f"\nMean over the rows: {', '.join(f'{e:.3f}' for e in means)} "
          f"(max / min {means.max() / means.min():.2f}). Vibration is left out: at 50 Hz its "
          "12–35 Hz shaking aliases.\n")
    out["rates"] = res


def _nees(r, p):
    q, C = estimate(r.ts, r.accel, r.gyro, None, p, covariance=True)
    return float(attitude_nees(q, C, r.orientation)[r.ts > 1.0].mean() / 3)


def section_honesty(args, out):
    rows, res = [], {}
    for model, rates in MODELS.items():
        spec = sensor(model, rates[0])
        for label, p in (("datasheet", filter_params_for(spec)), ("defaults", FilterParams())):
            if model == "ese650" and label == "defaults":
                p = profile_params("ese650")
                label = "ese650 profile"
            v = [_nees(sample_imu(motion(m, args.duration, seed=sd), spec, seed=sd), p)
                 for m in MOTIONS for sd in args.seeds[:2]]
            res[f"{model}:{label}"] = v
            rows.append([model, label, f"{np.mean(v):.2f}", f"{np.median(v):.2f}",
                         f"{min(v):.2f} – {max(v):.2f}"])
    print("## Covariance honesty: NEES / 3 of the attitude (1 = honest; heading aligned at "
          "the start)\n")
    print(md(["sensor", "filter parameters", "mean", "median", "range over runs"], rows) + "\n")
    out["honesty"] = res


def section_scale(args, out):
    rows, res = [], {}
    for model in ("consumer", "calibrated", "tactical"):
        spec = replace(sensor(model, MODELS[model][0]), gyro_scale_std=0.0,
                       gyro_scale_offset=(0.0, 0.0, 0.0))
        with_, without = [], []
        off = replace(FilterParams(), gyro_scale_std=1e-8, gyro_scale_walk=0.0)
        for m in MOTIONS:
            for sd in args.seeds[:2]:
                r = sample_imu(motion(m, args.duration, seed=sd), spec, seed=sd)
                with_.append(incl(estimate(r.ts, r.accel, r.gyro), r.orientation))
                without.append(incl(estimate(r.ts, r.accel, r.gyro, None, off), r.orientation))
        cost = np.mean(with_) / np.mean(without) - 1.0
        res[model] = {"with": float(np.mean(with_)), "without": float(np.mean(without)),
                      "cost": float(cost)}
        rows.append([model, f"{np.mean(with_):.3f}", f"{np.mean(without):.3f}", f"{100 * cost:+.1f} %"])
    print("## The gyro-scale state on sensors without scale error (defaults)\n")
    print(md(["sensor (scale error 0)", "with the state", "without", "cost"], rows) + "\n")
    out["scale"] = res


def section_bias(args, out):
    rows, res = [], {}
    spec = replace(sensor("calibrated", 100.0), gyro_bias_std=0.0, gyro_bias_walk=0.0)
    for m in ("rests", "slow", "fast"):
        for sign in (1.0, -1.0):
            r = sample_imu(motion(m, args.duration, seed=2), spec, seed=2)
            b = np.radians([sign, -0.7 * sign, 0.5 * sign])
            f = OrientationUKF()
            t_in = None
            for i in range(len(r)):
                f.update(r.ts[i], r.accel[i], r.gyro[i] + b)
                err = np.degrees(np.linalg.norm(f.gyro_bias - b))
                if t_in is None and err < 0.05:
                    t_in = r.ts[i] - r.ts[0]
                elif t_in is not None and err >= 0.05:
                    t_in = None
            final = float(np.degrees(np.linalg.norm(f.gyro_bias - b)))
            res[f"{m}:{sign:+g}"] = {"within_0.05_from_s": t_in, "final_dps": final}
            rows.append([m, f"{sign:+g} °/s", "never" if t_in is None else f"{t_in:.1f} s",
                         f"{final:.3f}"])
    print("## Gyro bias from ±1 °/s (calibrated sensor, 3 s rest at the start)\n")
    print(md(["motion", "bias (x, −0.7 y, 0.5 z)", "within 0.05 °/s from", "error at the end (°/s)"],
             rows) + "\n")
    out["bias"] = res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer seeds, shorter runs, small grids")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--sections", default=",".join(SECTIONS))
    ap.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = ap.parse_args(argv)
    sections = [s for s in args.sections.split(",") if s]
    bad = [s for s in sections if s not in SECTIONS]
    if bad:
        ap.error(f"unknown section(s) {bad}; choose from {SECTIONS}")
    # Seeds 1–3 were used to choose the defaults (benchmarks/tune_defaults.py); the
    # benchmark scores held-out seeds.
    args.seeds = [4] if args.quick else [4, 5, 6]
    args.duration = 20.0 if args.quick else 40.0
    PEERS.update({p.key: p for p in peerlib.available_peers()})
    # Smaller grids than on the real sets for the pure-Python peers (each grid point runs
    # them over ~3 million samples); their library defaults stay in.
    for key, grid in SIM_GRIDS.items():
        if key in PEERS:
            PEERS[key] = replace(PEERS[key], grid=peerlib._with_default(grid, PEERS[key].defaults))
    t0 = time.perf_counter()
    out = {"quick": args.quick, "seeds": args.seeds, "duration_s": args.duration}
    print("# ukf_orientation simulator benchmark\n")
    print(f"_{time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} CPUs, seeds {args.seeds}, "
          f"{args.duration:g} s per run{'; --quick' if args.quick else ''}._\n")
    if "accuracy" in sections:
        keys = make_runs(MODELS, args.seeds, args.duration)
        estimate(*(lambda r: (r.ts[:5], r.accel[:5], r.gyro[:5]))(_RECS[keys[0]]))  # compile
        section_accuracy(args, keys, out)
    for name, fn in (("rates", section_rates), ("honesty", section_honesty),
                     ("scale", section_scale), ("bias", section_bias)):
        if name in sections:
            fn(args, out)
    out["total_s"] = time.perf_counter() - t0
    print(f"_Benchmark total: {out['total_s']:.0f} s._")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
