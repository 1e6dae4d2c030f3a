#!/usr/bin/env python3
"""The offline smoother against the causal filter and VQF's offline estimator.

Sections (``--sections broad,ese650,sim``; default all):

broad
    The BROAD trials (``../shared/data/broad`` or ``--broad DIR``): ours causal
    (:func:`~ukf_orientation.core.filter.ukf.estimate`) and smoothed
    (:func:`~ukf_orientation.core.filter.smoother.smooth`), both at the generic defaults
    (nothing tuned here), VQF online (``vqf.VQF`` batch) and VQF offline
    (``vqf.offlineVQF``), both at their library defaults; 6-D inclination and 9-D total
    RMSE over the ``movement`` samples (``evaluation.broad_metrics``), per trial and mean;
    ours / VQF offline; the smoothed estimate's NEES (inclination, 2 degrees of freedom,
    / 2); CPU time of the forward pass and of the whole smoother.
ese650
    The ESE650 sets 1–6 (``../shared/data/ese650``) as ``evaluate`` scores them (the
    ``ese650`` profile and its calibration, heading aligned over the first second):
    tilt and total RMSE, causal and smoothed.
sim
    Simulated runs (the ``consumer`` and ``calibrated`` models, 60 s, seeds 1–3, motions
    slow / fast / translation; 6-D and 9-D with a 50 Hz magnetometer): RMSE and NEES,
    causal and smoothed.

Prints markdown tables; ``--json FILE`` writes every figure. Nothing here asserts
anything about timing. Units: SI inputs, errors in degrees, quaternions scalar-first
body→world.

    .venv/bin/python benchmarks/bench_smooth.py [--sections broad] [--json out/smooth.json]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

from ukf_orientation.core.data import broad  # noqa: E402
from ukf_orientation.core.data.evaluation import broad_metrics, inclination_nees  # noqa: E402
from ukf_orientation.core.filter.params import FilterParams  # noqa: E402
from ukf_orientation.core.filter.smoother import smooth  # noqa: E402
from ukf_orientation.core.filter.ukf import estimate  # noqa: E402


def _vqf(ts, accel, gyro, mag_ut, offline: bool) -> dict:
    import vqf

    dt = float(np.median(np.diff(ts)))
    g = np.ascontiguousarray(gyro, dtype=np.float64)
    a = np.ascontiguousarray(accel, dtype=np.float64)
    m = np.ascontiguousarray(mag_ut, dtype=np.float64)
    if offline:
        return vqf.offlineVQF(g, a, m, dt)
    return vqf.VQF(dt).updateBatch(g, a, m)


def section_broad(args, out: dict) -> None:
    rows = []
    p = FilterParams()
    paths = broad.trial_paths(args.broad)
    first = broad.load_trial(paths[0])          # numba's kernels loaded before any timing
    w = slice(0, 200)
    a0, g0 = (np.ascontiguousarray(x[w], dtype=np.float64) for x in (first.accel, first.gyro))
    for extra in ({}, dict(mag=np.asarray(first.mag[w], dtype=np.float64) * 1e-6)):
        estimate(first.ts[w], a0, g0, None, p, **extra)
        smooth(first.ts[w], a0, g0, None, p, **extra)
    for path in paths:
        t = broad.load_trial(path)
        ts = t.ts
        accel = np.ascontiguousarray(t.accel, dtype=np.float64)
        gyro = np.ascontiguousarray(t.gyro, dtype=np.float64)
        mag = np.ascontiguousarray(t.mag, dtype=np.float64)
        r: dict = {"trial": t.label}
        c0 = time.process_time()
        q_c = estimate(ts, accel, gyro, None, p)
        r["cpu_forward6"] = time.process_time() - c0
        c0 = time.process_time()
        s6 = smooth(ts, accel, gyro, None, p)
        r["cpu_smooth6"] = time.process_time() - c0
        c0 = time.process_time()
        q_c9 = estimate(ts, accel, gyro, None, p, mag=mag * 1e-6)
        r["cpu_forward9"] = time.process_time() - c0
        c0 = time.process_time()
        s9 = smooth(ts, accel, gyro, None, p, mag=mag * 1e-6)
        r["cpu_smooth9"] = time.process_time() - c0
        von, voff = _vqf(ts, accel, gyro, mag, False), _vqf(ts, accel, gyro, mag, True)
        mv = t.movement
        r["ours6"] = broad_metrics(q_c, t.quat, mv).inclination
        r["smooth6"] = broad_metrics(s6.q, t.quat, mv).inclination
        r["vqf6"] = broad_metrics(np.asarray(von["quat6D"]), t.quat, mv).inclination
        r["vqfoff6"] = broad_metrics(np.asarray(voff["quat6D"]), t.quat, mv).inclination
        r["ours9"] = broad_metrics(q_c9, t.quat, mv).total
        r["smooth9"] = broad_metrics(s9.q, t.quat, mv).total
        r["vqf9"] = broad_metrics(np.asarray(von["quat9D"]), t.quat, mv).total
        r["vqfoff9"] = broad_metrics(np.asarray(voff["quat9D"]), t.quat, mv).total
        ok = mv & np.isfinite(t.quat).all(axis=1)
        r["nees_fwd6"] = float(np.mean(inclination_nees(s6.q_forward, s6.cov_forward,
                                                        t.quat)[ok]) / 2)
        r["nees_smooth6"] = float(np.mean(inclination_nees(s6.q, s6.cov, t.quat)[ok]) / 2)
        rows.append(r)
        print(f"  {t.label}: " + ", ".join(f"{k} {v:.3f}" for k, v in r.items()
                                           if k != "trial"), file=sys.stderr, flush=True)
    keys = ["ours6", "smooth6", "vqf6", "vqfoff6", "ours9", "smooth9", "vqf9", "vqfoff9",
            "nees_fwd6", "nees_smooth6"]
    mean = {k: float(np.mean([r[k] for r in rows])) for k in keys}
    head = ("| trial | 6D ours | 6D smoothed | 6D VQF | 6D VQF offline | 6D sm./offl. "
            "| 9D ours | 9D smoothed | 9D VQF | 9D VQF offline | 9D sm./offl. |")
    lines = [head, "|" + "---|" * 11]
    for r in rows + [dict(mean, trial="**mean**")]:
        lines.append(f"| {r['trial']} | {r['ours6']:.2f} | {r['smooth6']:.2f} | "
                     f"{r['vqf6']:.2f} | {r['vqfoff6']:.2f} | "
                     f"{r['smooth6'] / r['vqfoff6']:.2f} | {r['ours9']:.2f} | "
                     f"{r['smooth9']:.2f} | {r['vqf9']:.2f} | {r['vqfoff9']:.2f} | "
                     f"{r['smooth9'] / r['vqfoff9']:.2f} |")
    print("\n".join(lines))
    cost6 = sum(r["cpu_smooth6"] - r["cpu_forward6"] for r in rows) / sum(
        r["cpu_forward6"] for r in rows)
    cost9 = sum(r["cpu_smooth9"] - r["cpu_forward9"] for r in rows) / sum(
        r["cpu_forward9"] for r in rows)
    print(f"\nNEES (inclination, /2) forward {mean['nees_fwd6']:.2f}, smoothed "
          f"{mean['nees_smooth6']:.2f}; smoothing cost on top of the forward pass: "
          f"{cost6:.2f}x (6D), {cost9:.2f}x (9D)")
    out["broad"] = {"trials": rows, "mean": mean, "cost6": cost6, "cost9": cost9}


def section_ese650(args, out: dict) -> None:
    from ukf_orientation.commands._common import (
        calibration_for, chosen_calibration, load_params, run_filter, vicon_sets)
    from ukf_orientation.core.data.evaluation import evaluate

    ns = argparse.Namespace(calibration=None, rest_bias="gyro", profile=None, params=None)
    params = load_params(None, "ese650")
    cal_file = chosen_calibration(ns, "ese650")
    rows = []
    for s in vicon_sets(Path(args.data_root), [1, 2, 3, 4, 5, 6]):
        imu, vicon = s.imu(), s.vicon()
        cal = calibration_for(imu, cal_file, "gyro")
        r = {"set": s.number}
        for key, sm in (("causal", False), ("smoothed", True)):
            q = run_filter(imu, cal, params, smooth=sm)
            m, _ = evaluate(imu.ts, q, vicon.ts, vicon.quats)
            r[key + "_tilt"], r[key + "_total"] = m.tilt, m.total
        rows.append(r)
    lines = ["| set | tilt causal | tilt smoothed | total causal | total smoothed |",
             "|---|---|---|---|---|"]
    mean = {k: float(np.mean([r[k] for r in rows])) for k in rows[0] if k != "set"}
    for r in rows + [dict(mean, set="**mean**")]:
        lines.append(f"| {r['set']} | {r['causal_tilt']:.2f} | {r['smoothed_tilt']:.2f} | "
                     f"{r['causal_total']:.2f} | {r['smoothed_total']:.2f} |")
    print("\n".join(lines))
    out["ese650"] = {"sets": rows, "mean": mean}


def section_sim(args, out: dict) -> None:
    from ukf_orientation.core import quaternion as quat
    from ukf_orientation.core.sim.magnetometer import MagSpec, sample_mag
    from ukf_orientation.core.sim.motions import motion
    from ukf_orientation.core.sim.sensors import filter_params_for, sample_imu, sensor

    rows = []
    for model in ("consumer", "calibrated"):
        for name in ("slow", "fast", "translation"):
            for seed in (1, 2, 3):
                rec = sample_imu(motion(name, 60.0, seed=seed), sensor(model), seed=seed)
                p = filter_params_for(sensor(model))
                ms = sample_mag(rec.ts, rec.orientation, MagSpec(rate_hz=50.0), seed=seed)
                for dim, extra in ((6, {}), (9, dict(mag=ms.mag, mag_ts=ms.ts))):
                    res = smooth(rec.ts, rec.accel, rec.gyro, None, p, **extra)
                    r = {"model": model, "motion": name, "seed": seed, "dim": dim}
                    for key, q, C in (("fwd", res.q_forward, res.cov_forward),
                                      ("smooth", res.q, res.cov)):
                        e = quat.to_rotvec(quat.multiply(rec.orientation, quat.conjugate(q)))
                        if dim == 6:
                            e, C = e[:, :2], C[:, :2, :2]
                        d = np.einsum("mi,mij,mj->m", e, np.linalg.inv(C), e)
                        r[key + "_rmse"] = float(np.degrees(np.sqrt(np.mean(
                            np.sum(e * e, axis=1)))))
                        r[key + "_nees"] = float(np.mean(d) / e.shape[1])
                    rows.append(r)
    lines = ["| dim | runs | RMSE causal | RMSE smoothed | smoothed better in | NEES causal "
             "| NEES smoothed |", "|---|---|---|---|---|---|---|"]
    for dim in (6, 9):
        rs = [r for r in rows if r["dim"] == dim]
        lines.append(
            f"| {dim}D ({'inclination' if dim == 6 else 'total'}) | {len(rs)} | "
            f"{np.mean([r['fwd_rmse'] for r in rs]):.3f} | "
            f"{np.mean([r['smooth_rmse'] for r in rs]):.3f} | "
            f"{sum(r['smooth_rmse'] < r['fwd_rmse'] for r in rs)} | "
            f"{np.median([r['fwd_nees'] for r in rs]):.2f} | "
            f"{np.median([r['smooth_nees'] for r in rs]):.2f} |")
    print("\n".join(lines))
    print("(NEES: median over the runs of the run's mean NEES / degrees of freedom)")
    out["sim"] = rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections", default="broad,ese650,sim")
    ap.add_argument("--broad", default=str(REPO.parent / "shared" / "data" / "broad"))
    ap.add_argument("--data-root", default=str(REPO.parent / "shared" / "data" / "ese650"))
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    out: dict = {}
    for sec in args.sections.split(","):
        print(f"\n## {sec}\n")
        {"broad": section_broad, "ese650": section_ese650, "sim": section_sim}[sec](args, out)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
