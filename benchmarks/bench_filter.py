#!/usr/bin/env python3
"""Benchmark the orientation UKF against standard filters on the ESE650 sets 1–6.

Prints markdown tables ready to paste into docs/filter.md (and writes them, with the full
tuning grids, as JSON with ``--json FILE``). Nothing here asserts anything about timing.

Sections (``--sections accuracy,factory,cost``; default all):

accuracy
    Datasheet sensitivities + rest-period biases (no ground truth used). Per set and mean
    RMS error (total = geodesic, tilt = gravity direction; degrees, initial heading
    removed) of: ours (the ``ese650`` profile, what every ESE650 command applies), gyro
    integration, VQF, ahrs Madgwick, Mahony, EKF, UKF (if ``ahrs.filters`` has one) and
    imufusion. Each peer is tuned by a small grid over its main gains *on the same sets*
    and reported at its best mean total; the profile was tuned on these sets too (with the
    simulated board, ``benchmarks/tune_profile.py``).
factory
    Leave-one-out factory calibration: for set N, ``fit_calibration`` on the other five,
    then this recording's rest gyro bias on top; ours and the tuned peers re-scored.
cost
    Time per filter update on one core (median of repeats over 3000 samples of set 1
    after a warm-up; numba compile time reported separately as the first-call time).
cost9d (also part of ``cost``)
    The same with a magnetometer, on BROAD's first trial (``--broad DIR``, real field
    samples at the IMU rate): ours' streaming ``update`` + ``update_mag`` per sample
    against ahrs Madgwick ``updateMARG`` and imufusion ``update`` with the magnetometer.

Run from anywhere: ``.venv/bin/python benchmarks/bench_filter.py [--quick]``.
``ahrs`` and ``imufusion`` are development-only extras used here, never by the package.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

import peers as peerlib  # noqa: E402

from ukf_orientation.core import quaternion as quat  # noqa: E402
from ukf_orientation.core.data.calibration import Calibration  # noqa: E402
from ukf_orientation.core.data.datasets import find_sets  # noqa: E402
from ukf_orientation.core.data.evaluation import evaluate, tilt_mounting  # noqa: E402
from ukf_orientation.core.filter.ukf import (  # noqa: E402
    OrientationUKF, estimate, initial_attitude, params_for)
from ukf_orientation.core.filter.profiles import profile_params  # noqa: E402
from ukf_orientation.core.filter.params import FilterParams  # noqa: E402

SECTIONS = ("accuracy", "factory", "cost", "cost9d")
OURS = "ours"
OURS_LABEL = "**ours** (UKF, `ese650` profile)"
PROFILE = "ese650"


# ---- data -------------------------------------------------------------------------------
@dataclass
class SetData:
    number: int
    ts: np.ndarray
    accel: np.ndarray
    gyro: np.ndarray          # calibrated, as measured (ours ignores it where frozen)
    frozen: np.ndarray
    gyro_peer: np.ndarray     # the same with the frozen samples set to 0 (for the peers)
    q0: np.ndarray
    vicon_ts: np.ndarray
    vicon_q: np.ndarray
    calibration: Calibration


def prepare(number, imu, vicon, cal: Calibration) -> SetData:
    accel, gyro, frozen = cal.apply(imu.counts)
    gp = gyro.copy()
    gp[frozen] = 0.0
    return SetData(number, imu.ts, np.ascontiguousarray(accel), np.ascontiguousarray(gyro),
                   frozen, np.ascontiguousarray(gp), initial_attitude(accel[0]), vicon.ts,
                   vicon.quats, cal)


# Filled in by the parent before the worker pool forks: {calibration key: [SetData]}.
_DATA: dict[str, list[SetData]] = {}


def _run_filter(key: str, params: dict, d: SetData) -> np.ndarray:
    if key == OURS:
        # As the CLI does: a calibration that states its gyro-scale uncertainty sets the
        # filter's initial scale std (a factory fit does; the datasheet does not).
        base = profile_params(PROFILE)
        return estimate(d.ts, d.accel, d.gyro, ~d.frozen,
                        params_for(replace(base, **params), d.calibration))
    return _PEERS[key].run(d.ts, d.accel, d.gyro_peer, d.q0, **params)


def _score(task):
    """Worker: one filter with one parameter set over every set of one calibration."""
    key, params, cal_key = task
    t0 = time.perf_counter()
    per_set = {}
    for d in _DATA[cal_key]:
        try:
            q = _run_filter(key, params, d)
        except Exception as exc:  # a peer that blows up (e.g. ahrs UKF's Cholesky)
            err = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            return key, params, cal_key, {"error": f"set {d.number}: {err}"}, \
                time.perf_counter() - t0
        m, _ = evaluate(d.ts, q, d.vicon_ts, d.vicon_q)
        per_set[d.number] = {**m.as_dict(), **mounting_removed(d, q)}
    return key, params, cal_key, per_set, time.perf_counter() - t0


def mounting_removed(d: SetData, q: np.ndarray) -> dict:
    """``tilt_body``: the tilt RMS (degrees, as ``evaluate``) once one constant body-side
    rotation is removed, and ``body_deg`` its angle: the IMU's axes and the Vicon markers'
    are not the same, so that part of the accelerometer–Vicon disagreement shows as what
    it is, not as filter error. The rotation is fitted on the gravity directions alone
    (``evaluation.tilt_mounting``), so a heading error does not pull it."""
    inside = (d.vicon_ts >= d.ts[0]) & (d.vicon_ts <= d.ts[-1])
    qe = quat.interpolate(d.ts, q, d.vicon_ts[inside])
    body = tilt_mounting(qe, d.vicon_q[inside])
    mb, _ = evaluate(d.ts, quat.multiply(q, body), d.vicon_ts, d.vicon_q)
    return {"tilt_body": mb.tilt,
            "body_deg": float(np.degrees(quat.angle_between(body, quat.identity())))}


def _failed(per_set: dict) -> bool:
    return "error" in per_set


def _mean(per_set: dict, what: str) -> float:
    if _failed(per_set):
        return float("inf")
    return float(np.mean([m[what] for m in per_set.values()]))


_PEERS: dict[str, peerlib.Peer] = {}


def run_tasks(tasks, jobs: int) -> list:
    weight = {k: p.weight for k, p in _PEERS.items()}
    weight[OURS] = 0.1
    tasks = sorted(tasks, key=lambda t: -weight[t[0]])
    if jobs <= 1:
        return [_score(t) for t in tasks]
    with mp.get_context("fork").Pool(jobs) as pool:
        return list(pool.imap_unordered(_score, tasks))


# ---- formatting --------------------------------------------------------------------------
def md_table(header: list[str], rows: list[list[str]], align: str | None = None) -> str:
    align = align or ("l" + "r" * (len(header) - 1))
    sep = ["---:" if a == "r" else ":---" for a in align]
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join(sep) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def cell(m: dict) -> str:
    return f"{m['total']:.2f} / {m['tilt']:.2f}"


def accuracy_table(rows: list[tuple[str, str, dict]], numbers: list[int]) -> str:
    """rows: (label, params text, per_set) → one table, cells 'total / tilt'."""
    header = ["filter", "params"] + [f"set {n}" for n in numbers] + ["**mean**"]
    body = []
    for label, ptxt, per in rows:
        mean = {"total": _mean(per, "total"), "tilt": _mean(per, "tilt")}
        body.append([label, ptxt] + [cell(per[n]) for n in numbers] + [f"**{cell(mean)}**"])
    return md_table(header, body, "ll" + "r" * (len(numbers) + 1))


def mounting_table(rows: list[tuple[str, str, dict]], numbers: list[int]) -> str:
    """rows as :func:`accuracy_table` → cells 'tilt → tilt with the mounting removed
    (its angle)', degrees."""
    header = ["filter"] + [f"set {n}" for n in numbers] + ["**mean**"]
    body = []
    for label, _, per in rows:
        if _failed(per):
            continue
        cells = [f"{per[n]['tilt']:.2f} → {per[n]['tilt_body']:.2f} "
                 f"({per[n]['body_deg']:.1f}°)" for n in numbers]
        body.append([label] + cells + [f"**{_mean(per, 'tilt'):.2f} → "
                                       f"{_mean(per, 'tilt_body'):.2f}**"])
    return md_table(header, body, "l" + "r" * (len(numbers) + 1))


MOUNTING_NOTE = (
    "Tilt RMS in degrees as above, then with one constant mounting rotation (body side) "
    "removed, its angle in brackets (`evaluation.tilt_mounting`: fitted on the gravity "
    "directions alone, so a heading error does not pull it): the IMU's axes and the Vicon "
    "markers' differ on this board, so part of every filter's tilt is the "
    "accelerometer–Vicon disagreement (1.1–1.4° at rest), not filter error.")


def flag_peer_wins(rows, numbers) -> list[str]:
    """Sets (and the mean) where a peer's total or tilt beats ours."""
    ours = next(per for label, _, per in rows if label == OURS_LABEL)
    out = []
    for label, _, per in rows:
        if label == OURS_LABEL:
            continue
        for what in ("total", "tilt"):
            wins = [n for n in numbers if per[n][what] < ours[n][what]]
            if wins:
                out.append(f"{label} beats ours on {what} in set(s) "
                           + ", ".join(f"{n} ({per[n][what]:.2f} vs {ours[n][what]:.2f})"
                                       for n in wins))
            if _mean(per, what) < _mean(ours, what):
                out.append(f"{label} beats ours on mean {what} "
                           f"({_mean(per, what):.2f} vs {_mean(ours, what):.2f})")
    return out


# ---- sections ----------------------------------------------------------------------------
def section_accuracy(args, numbers, out, printing=True):
    grid_key = "quick_grid" if args.quick else "grid"
    tasks = [(OURS, {}, "datasheet")]
    for p in _PEERS.values():
        tasks += [(p.key, g, "datasheet") for g in getattr(p, grid_key)]
        if p.defaults not in getattr(p, grid_key):
            tasks.append((p.key, p.defaults, "datasheet"))
    t0 = time.perf_counter()
    results = run_tasks(tasks, args.jobs)
    wall = time.perf_counter() - t0
    cpu = sum(r[4] for r in results)
    by_key: dict[str, list] = {}
    for key, params, _, per, el in results:
        by_key.setdefault(key, []).append((params, per, el))
    best: dict[str, tuple[dict, dict]] = {}
    for key, lst in by_key.items():
        params, per, _ = min(lst, key=lambda r: _mean(r[1], "total"))
        best[key] = (params, per)

    rows = [(OURS_LABEL, "profile", best[OURS][1])]
    for p in _PEERS.values():
        params, per = best[p.key]
        label = p.label + (" (tuned)" if p.tuned else "")
        rows.append((label, peerlib.format_params(params), per))
    table = accuracy_table(rows, numbers)

    grid_rows = []
    grid_json = {}
    edge_notes = []
    for p in _PEERS.values():
        lst = by_key[p.key]
        dflt = next((per for prm, per, _ in lst if prm == p.defaults), None)
        params, per = best[p.key]
        means = [_mean(r[1], "total") for r in lst]
        at_edge = []
        for name in params:
            values = sorted({prm[name] for prm, _, _ in lst})
            low_edge = params[name] == values[0] and name not in p.floors
            if len(values) > 2 and (low_edge or params[name] == values[-1]):
                at_edge.append(name)
        if at_edge and p.tuned:
            edge_notes.append(f"{p.label}: best {', '.join(at_edge)} at the edge of the grid")
        grid_rows.append([
            p.label, str(len(lst)),
            f"{_mean(dflt, 'total'):.2f} / {_mean(dflt, 'tilt'):.2f}" if dflt else "—",
            f"{_mean(per, 'total'):.2f} / {_mean(per, 'tilt'):.2f}",
            f"{min(means):.2f} – {max(means):.2f}", peerlib.format_params(params),
            f"{sum(r[2] for r in lst):.1f}"])
        grid_json[p.key] = [{"params": prm, "mean_total": _mean(per_, "total"),
                             "mean_tilt": _mean(per_, "tilt"), "per_set": per_, "cpu_s": el}
                            for prm, per_, el in sorted(lst, key=lambda r: _mean(r[1], "total"))]
    grid_table = md_table(
        ["peer", "grid points", "default gains: mean total / tilt",
         "tuned: mean total / tilt", "range of mean total", "best params", "CPU s"],
        grid_rows, "lrrrrlr")
    wins = flag_peer_wins(rows, numbers)
    if printing:
        print("## Accuracy — datasheet calibration + rest-period biases (no ground truth)\n")
        print("RMS error in degrees, `total / tilt` (total: geodesic angle; tilt: angle "
              "between true and estimated gravity direction), initial heading removed, "
              "sets 1–6.\n")
        print(table + "\n")
        print(MOUNTING_NOTE + "\n")
        print(mounting_table(rows, numbers) + "\n")
        print(_notes_common(args))
        print("### Peer tuning grids (scored on the same sets 1–6)\n")
        print(grid_table + "\n")
        if edge_notes:
            print("Grid edges: " + "; ".join(edge_notes) + ".\n")
        print(f"_{len(tasks)} runs of 6 sets: {wall:.0f} s wall, {cpu:.0f} s CPU, "
              f"{args.jobs} worker(s)._\n")
        if wins:
            print("Where a peer beats ours:\n")
            print("\n".join(f"- {w}" for w in wins) + "\n")
    out["accuracy"] = {
        "calibration": "datasheet + rest biases",
        "rows": [{"filter": label, "params": ptxt, "per_set": per,
                  "mean_total": _mean(per, "total"), "mean_tilt": _mean(per, "tilt"),
                  "mean_tilt_body": _mean(per, "tilt_body")}
                 for label, ptxt, per in rows],
        "grids": grid_json, "grid_edges": edge_notes, "peer_wins": wins,
        "wall_s": wall, "cpu_s": cpu}
    return {k: v[0] for k, v in best.items() if k != OURS}


def _notes_common(args) -> str:
    notes = [
        "Every filter gets the same calibrated SI data and the real per-sample time steps "
        "(median 9.6 ms, with jitter): the peers are driven through their per-sample update "
        "calls with `dt = ts[i] − ts[i−1]` because their batch APIs take only a fixed rate.",
        "During our detected frozen-gyro samples the peers get gyro = 0 (ours gets 'gyro "
        "missing'). That uses our fault detector on their behalf — generous to them "
        "(without it they integrate a fake 8–12 °/s). Note: ahrs Madgwick and Mahony skip "
        "the whole update when the gyro is exactly 0, so they hold their attitude there.",
        "All peers start from the accel-levelled first sample (ahrs `q0=`, imufusion "
        "`set_quaternion` + `skip_startup`).",
        "The peers are tuned by a grid over their main gains on these same six sets and "
        "shown at their best mean total. Ours runs with the `ese650` profile, which was "
        "tuned on these six sets too, together with the simulated ESE650-like board "
        "(`benchmarks/tune_profile.py`): both sides are in-sample here; the simulator "
        "benchmark (`bench_sim.py`) is the out-of-sample one.",
    ]
    if args.quick:
        notes.append("`--quick`: reduced grids and repeats; not for publication.")
    return "\n".join(f"- {n}" for n in notes) + "\n"


def section_factory(args, sets, numbers, tuned, out):
    try:
        from ukf_orientation.core.data import calibration_fit as cf
    except ImportError as exc:
        msg = (f"factory section skipped: ukf_orientation.core.data.calibration_fit is not "
               f"available ({exc})")
        print(f"## Accuracy — factory calibration, leave-one-out\n\n_{msg}_\n")
        out["factory"] = {"skipped": msg}
        return
    t0 = time.perf_counter()
    folds = []
    fac, relevel = [], []
    for i, (n, imu, vicon) in enumerate(sets):
        train = [(im, vi) for j, (_, im, vi) in enumerate(sets) if j != i]
        tf = time.perf_counter()
        fitted = cf.fit_calibration(train)
        fit_s = time.perf_counter() - tf
        cal = cf.factory_then_rest(fitted, imu.counts, imu.ts)
        cal_relevel = Calibration.from_rest(imu.counts, imu.ts, base=fitted)
        fac.append(prepare(n, imu, vicon, cal))
        relevel.append(prepare(n, imu, vicon, cal_relevel))
        ds = Calibration.datasheet()
        folds.append({
            "set": n, "trained_on": [m for m, _, _ in sets if m != n], "fit_s": fit_s,
            "source": cal.source, "calibration": cal.to_dict(),
            "gyro_scale_vs_datasheet_pct": [100.0 * (s / d - 1.0) for s, d in
                                            zip(fitted.gyro_scale, ds.gyro_scale)],
            "accel_scale_vs_datasheet_pct": [100.0 * (s / d - 1.0) for s, d in
                                             zip(fitted.accel_scale, ds.accel_scale)]})
    _DATA["factory"] = fac
    _DATA["factory_relevel"] = relevel
    fit_wall = time.perf_counter() - t0
    tasks = [(OURS, {}, "factory"), (OURS, {}, "factory_relevel")]
    tasks += [(p.key, tuned.get(p.key, p.defaults), "factory") for p in _PEERS.values()]
    t1 = time.perf_counter()
    results = run_tasks(tasks, args.jobs)
    wall = time.perf_counter() - t1
    res = {(k, c): per for k, _, c, per, _ in results}
    relevel_label = "ours, accel bias re-levelled at rest"
    rows = [(OURS_LABEL, "profile", res[(OURS, "factory")]),
            (relevel_label, "profile", res[(OURS, "factory_relevel")])]
    for p in _PEERS.values():
        label = p.label + (" (tuned)" if p.tuned else "")
        rows.append((label, peerlib.format_params(tuned.get(p.key, p.defaults)),
                     res[(p.key, "factory")]))
    table = accuracy_table(rows, numbers)
    scale_rows = [[f"set {f['set']}", ", ".join(map(str, f["trained_on"]))]
                  + [f"{v:+.1f} %" for v in f["gyro_scale_vs_datasheet_pct"]]
                  + [f"{v:+.1f} %" for v in f["accel_scale_vs_datasheet_pct"]]
                  for f in folds]
    scale_table = md_table(["held-out set", "fitted on", "gyro x", "gyro y", "gyro z",
                            "accel x", "accel y", "accel z"], scale_rows, "llrrrrrr")
    wins = flag_peer_wins([r for r in rows if r[0] != relevel_label], numbers)
    how = ("`calibration_fit.factory_then_rest`: the fitted scales and accelerometer bias, "
           "with this recording's rest gyro bias" if hasattr(cf, "factory_then_rest") else
           "`Calibration.from_rest(counts, ts, base=fitted)`")
    print("## Accuracy — factory calibration, leave-one-out\n")
    print("For each set N the calibration is fitted against Vicon on the other five sets "
          f"(`fit_calibration`), then applied to set N via {how}. Same metrics as above; "
          "peers keep the gains tuned above (on all six sets, including N).\n")
    print(table + "\n")
    print(MOUNTING_NOTE + "\n")
    print(mounting_table(rows, numbers) + "\n")
    print(f"- The row '{relevel_label}' uses `Calibration.from_rest(counts, ts, "
          "base=fitted)` instead, which also replaces the fitted accelerometer bias by the "
          "'level at rest' one.")
    print("- During frozen-gyro samples the peers again get gyro = 0.\n")
    print("Fitted scales relative to the datasheet (per fold):\n")
    print(scale_table + "\n")
    print(f"_6 fits: {fit_wall:.1f} s; {len(tasks)} runs of 6 sets: {wall:.0f} s wall._\n")
    if wins:
        print("Where a peer beats ours:\n")
        print("\n".join(f"- {w}" for w in wins) + "\n")
    out["factory"] = {
        "method": how, "folds": folds,
        "rows": [{"filter": label, "params": ptxt, "per_set": per,
                  "mean_total": _mean(per, "total"), "mean_tilt": _mean(per, "tilt"),
                  "mean_tilt_body": _mean(per, "tilt_body")}
                 for label, ptxt, per in rows],
        "peer_wins": wins, "fit_wall_s": fit_wall, "wall_s": wall}


_FIRST_CALL = r"""
import json, time
t0 = time.perf_counter()
import numpy as np
from ukf_orientation.core.filter.ukf import OrientationUKF
f = OrientationUKF()
t1 = time.perf_counter()
a = np.array([0.1, 0.2, 9.7]); g = np.array([0.01, -0.02, 0.03])
f.update(0.0, a, g)          # the first call compiles (or loads) the kernel
t2 = time.perf_counter()
f.update(0.01, a, g)
t3 = time.perf_counter()
print(json.dumps({"import_construct_s": t1 - t0, "first_update_s": t2 - t1,
                  "second_update_s": t3 - t2, "use_kernel": f.use_kernel}))
"""


def _first_call(cold: bool) -> dict:
    env = dict(os.environ)
    tmp = None
    if cold:
        tmp = tempfile.TemporaryDirectory(prefix="bench_numba_cache_")
        env["NUMBA_CACHE_DIR"] = tmp.name       # empty cache: forces a real compile
    try:
        r = subprocess.run([sys.executable, "-c", _FIRST_CALL], env=env, cwd=str(REPO),
                           capture_output=True, text=True, timeout=600)
        if r.returncode != 0:
            return {"error": r.stderr.strip().splitlines()[-1] if r.stderr else "failed"}
        return json.loads(r.stdout.strip().splitlines()[-1])
    finally:
        if tmp is not None:
            tmp.cleanup()


def _us(v: float) -> str:
    return f"{v:.2f}" if v < 10 else f"{v:.1f}" if v < 1000 else f"{v:.0f}"



def _time_steppers(rows, start: int, warm: int, repeats: int) -> dict:
    """µs per call of each row's stepper: ``rows`` of ``(key, label, make, count)``, where
    ``make()`` gives a fresh ``step(i)``; each repeat warms a fresh one up on the ``warm``
    samples before ``start``, then times ``count`` calls from ``start``; the median of the
    repeats, with their range."""
    results = {}
    for key, lab, make, count in rows:
        per = []
        for _ in range(repeats):
            step = make()
            for i in range(start - warm, start):
                step(i)
            tt = time.perf_counter_ns()
            for i in range(start, start + count):
                step(i)
            per.append((time.perf_counter_ns() - tt) / 1e3 / count)
        results[key] = {"label": lab, "us_per_update": statistics.median(per),
                        "min_us": min(per), "max_us": max(per), "samples": count,
                        "repeats": repeats}
    return results

def section_cost(args, sets, tuned, out):
    n_s, imu, _ = sets[0]
    cal = Calibration.from_rest(imu.counts, imu.ts)
    accel, gyro, frozen = cal.apply(imu.counts)
    accel = np.ascontiguousarray(accel)
    gyro = np.ascontiguousarray(gyro)
    gp = gyro.copy()
    gp[frozen] = 0.0
    ts = imu.ts
    n = 1000 if args.quick else 3000
    n_ref = 100 if args.quick else 300
    warm = 200
    start = 1200       # set 1: warm-up from 1000, timed from 1200 on: moving, no frozen gyro
    start = min(start, len(ts) - n - 1)
    repeats = 3 if args.quick else 7
    valid = [bool(v) for v in ~frozen]
    tsl = [float(t) for t in ts]
    q0 = initial_attitude(accel[start - warm])

    first = {"cold": _first_call(True), "cached": _first_call(False)}

    def ours_factory(use_kernel, params=None):
        def make():
            f = OrientationUKF(params or FilterParams(), use_kernel=use_kernel)

            def step(i, f=f):
                f.update(tsl[i], accel[i], gyro[i], valid[i])
            return step
        return make

    def peer_factory(key):
        def make():
            # q0 for the warm-up start; steppers index the full arrays.
            return peerlib.make_steppers(ts, accel, gp, q0, tuned)[key]
        return make

    def noop_factory():
        def make():
            def step(i):
                pass
            return step
        return make

    rows = [("ours_kernel", "**ours**, `OrientationUKF.update` (numba kernel, defaults)",
             ours_factory(True), n),
            ("ours_profile", "ours, `OrientationUKF.update`, `ese650` profile (gravity "
             "update on)", ours_factory(True, profile_params(PROFILE)), n),
            ("ours_reference", "ours, reference path (`use_kernel=False`)",
             ours_factory(False), n_ref)]
    labels = {"madgwick": "ahrs Madgwick `updateIMU`", "mahony": "ahrs Mahony `updateIMU`",
              "ekf": "ahrs EKF `update`", "ahrs_ukf": "ahrs UKF `update`",
              "imufusion": "imufusion `update_no_magnetometer` (C)"}
    have = peerlib.make_steppers(ts[:10], accel[:10], gp[:10], q0, tuned)
    for key, lab in labels.items():
        if key in have:
            rows.append((key, lab, peer_factory(key), n))
    rows.append(("python_call", "empty Python call (loop overhead, included above)",
                 noop_factory(), n))

    # `estimate` over a whole array: the kernel's compiled loop, no Python call per sample.
    seg = slice(start - warm, start + n)
    estimate(ts[seg][:10], accel[seg][:10], gyro[seg][:10])
    batch = []
    for _ in range(repeats):
        tt = time.perf_counter_ns()
        estimate(ts[seg], accel[seg], gyro[seg], np.asarray(valid)[seg])
        batch.append((time.perf_counter_ns() - tt) / 1e3 / (n + warm))
    t0 = time.perf_counter()
    results = {"ours_batch": {"label": "ours, `estimate()` over the array (compiled loop)",
                              "us_per_update": statistics.median(batch), "min_us": min(batch),
                              "max_us": max(batch), "samples": n + warm, "repeats": repeats}}
    results.update(_time_steppers(rows, start, warm, repeats))
    wall = time.perf_counter() - t0
    ref = results.get("madgwick", {}).get("us_per_update")
    body = []
    for key, lab, _, count in [("ours_batch", results["ours_batch"]["label"], None,
                                n + warm)] + rows:
        r = results[key]
        ratio = f"{r['us_per_update'] / ref:.2f}×" if ref else "—"
        body.append([lab, _us(r["us_per_update"]),
                     f"{_us(r['min_us'])} – {_us(r['max_us'])}", ratio, str(count)])
    table = md_table(["filter update", "µs / update (median)", "range over repeats",
                      "vs Madgwick", "samples timed"], body, "lrrrr")
    env_threads = {k: os.environ[k] for k in sorted(os.environ)
                   if k.startswith(("OPENBLAS", "OMP_", "MKL_", "NUMBA_"))}
    print("## Cost per filter update (one core)\n")
    print(f"Set {n_s}, samples {start}–{start + n - 1} (moving, no frozen gyro) after "
          f"{warm} untimed warm-up updates on a fresh filter; median of {repeats} repeats "
          "(the reference path times fewer samples). Each figure includes the Python call "
          "of the loop (last row).\n")
    print(table + "\n")
    fc = []
    for what, r in first.items():
        if "error" in r:
            fc.append(f"{what}: failed ({r['error']})")
        else:
            fc.append(f"{'empty cache (real numba compile)' if what == 'cold' else 'on-disk numba cache as found'}: "
                      f"first `update` {r['first_update_s']:.2f} s "
                      f"(import + construct {r['import_construct_s']:.2f} s, "
                      f"second update {r['second_update_s'] * 1e6:.0f} µs)")
    print("First call of ours in a fresh process (not in the figures above): "
          + "; ".join(fc) + ".\n")
    print(f"_Thread env as found (unchanged): "
          f"{', '.join(f'{k}={v}' for k, v in env_threads.items()) or 'none set'}; "
          f"{wall:.0f} s._\n")
    out["cost"] = {"set": n_s, "start": start, "warmup": warm, "repeats": repeats,
                   "results": results, "first_call": first, "thread_env": env_threads,
                   "wall_s": wall}


def section_cost_9d(args, out):
    """Cost per update with a magnetometer: ours (``update`` + ``update_mag``) against ahrs
    Madgwick ``updateMARG`` and imufusion with the magnetometer, one core, the same
    process, BROAD's first trial."""
    from ukf_orientation.core.data import broad

    try:
        path = broad.trial_paths(args.broad)[0]
    except Exception as exc:  # noqa: BLE001 - say why the rows are missing
        print(f"## Cost per update with a magnetometer\n\n_skipped: {exc}_\n")
        out["cost9d"] = {"skipped": str(exc)}
        return
    t = broad.load_trial(path)
    ts = np.ascontiguousarray(t.ts, dtype=np.float64)
    accel = np.ascontiguousarray(t.accel, dtype=np.float64)
    gyro = np.ascontiguousarray(t.gyro, dtype=np.float64)
    mag = np.ascontiguousarray(t.mag, dtype=np.float64) * 1e-6        # tesla
    tsl = [float(v) for v in ts]
    n = 1000 if args.quick else 3000
    warm = 500
    start = int(np.argmax(t.movement)) + 500          # moving
    start = min(start, len(ts) - n - 1)
    repeats = 3 if args.quick else 7
    q0 = peerlib.initial_attitude_9d(accel[start - warm], mag[start - warm])

    def ours_factory(use_kernel):
        def make():
            f = OrientationUKF(FilterParams(), use_kernel=use_kernel)

            def step(i, f=f):
                f.update(tsl[i], accel[i], gyro[i])
                f.update_mag(tsl[i], mag[i])
            return step
        return make

    def ours6_factory():
        def make():
            f = OrientationUKF(FilterParams())

            def step(i, f=f):
                f.update(tsl[i], accel[i], gyro[i])
            return step
        return make

    def peer_factory(key):
        def make():
            return peerlib.make_steppers_9d(ts, accel, gyro, mag, q0, {})[key]
        return make

    rows = [("ours_mag", "**ours**, `OrientationUKF.update` + `update_mag` (numba kernels, "
             "defaults)", ours_factory(True), n),
            ("ours_6d", "ours, `update` alone (6-D, same samples)", ours6_factory(), n),
            ("ours_mag_reference", "ours, reference path with the magnetometer "
             "(`use_kernel=False`)", ours_factory(False), max(n // 10, 100))]
    labels = {"madgwick_marg": "ahrs Madgwick `updateMARG`",
              "imufusion9": "imufusion `update` with the magnetometer (C)"}
    have = peerlib.make_steppers_9d(ts[:10], accel[:10], gyro[:10], mag[:10], q0, {})
    rows += [(k, lab, peer_factory(k), n) for k, lab in labels.items() if k in have]
    ours_factory(True)()(start)                                  # compile / load
    t0 = time.perf_counter()
    results = _time_steppers(rows, start, warm, repeats)
    wall = time.perf_counter() - t0
    ref = results.get("madgwick_marg", {}).get("us_per_update")
    body = [[r["label"], _us(r["us_per_update"]), f"{_us(r['min_us'])} – {_us(r['max_us'])}",
             f"{r['us_per_update'] / ref:.2f}×" if ref else "—", str(r["samples"])]
            for r in results.values()]
    table = md_table(["filter update (9-D)", "µs / update (median)", "range over repeats",
                      "vs Madgwick MARG", "samples timed"], body, "lrrrr")
    print("## Cost per update with a magnetometer (one core)\n")
    print(f"BROAD trial {t.label}, samples {start}–{start + n - 1} (moving; a field sample "
          f"with every IMU sample, 285.7 Hz) after {warm} untimed warm-up updates on a fresh "
          f"filter; median of {repeats} repeats; each figure includes the Python call of "
          f"the loop.\n")
    print(table + "\n")
    print(f"_{wall:.0f} s._\n")
    out["cost9d"] = {"trial": t.label, "start": start, "warmup": warm, "repeats": repeats,
                     "results": results, "wall_s": wall,
                     "ratio_vs_madgwick_marg": (results["ours_mag"]["us_per_update"] / ref
                                                if ref else None)}


# ---- main --------------------------------------------------------------------------------
def _versions() -> dict:
    v = {"python": platform.python_version(), "numpy": np.__version__}
    for mod in ("numba", "ahrs", "imufusion", "scipy"):
        try:
            m = __import__(mod)
            v[mod] = getattr(m, "__version__", None)
            if v[mod] is None:
                from importlib.metadata import version
                v[mod] = version(mod)
        except Exception:
            v[mod] = None
    return v


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _git_rev() -> str | None:
    try:
        r = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=str(REPO),
                           capture_output=True, text=True, timeout=10)
        return r.stdout.strip() or None
    except Exception:
        return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data-root", default=str(REPO.parent / "shared" / "data" / "ese650"),
                    help="ESE650 data root (default: ../shared/data/ese650 from the repo root)")
    ap.add_argument("--broad", default=str(REPO.parent / "shared" / "data" / "broad"),
                    help="BROAD trials for the 9-D cost rows (default ../shared/data/broad)")
    ap.add_argument("--quick", action="store_true",
                    help="smaller grids and fewer repeats (smoke run)")
    ap.add_argument("--json", metavar="FILE", help="also write all results as JSON")
    ap.add_argument("--sections", default=",".join(SECTIONS),
                    help=f"comma-separated subset of {','.join(SECTIONS)}")
    ap.add_argument("--jobs", type=int, default=2,
                    help="worker processes for the accuracy runs (default 2)")
    args = ap.parse_args(argv)
    sections = [s.strip() for s in args.sections.split(",") if s.strip()]
    bad = [s for s in sections if s not in SECTIONS]
    if bad:
        ap.error(f"unknown section(s) {', '.join(bad)}; choose from {', '.join(SECTIONS)}")

    t_start = time.perf_counter()
    _PEERS.update({p.key: p for p in peerlib.available_peers()})
    ds = find_sets(args.data_root, with_vicon=True)
    sets = [(s.number, s.imu(), s.vicon()) for s in ds]
    numbers = [n for n, _, _ in sets]
    _DATA["datasheet"] = [prepare(n, imu, vi, Calibration.from_rest(imu.counts, imu.ts))
                          for n, imu, vi in sets]
    # Compile/load our kernel once in the parent so the forked workers inherit it.
    d0 = _DATA["datasheet"][0]
    estimate(d0.ts[:5], d0.accel[:5], d0.gyro[:5], None, FilterParams())

    v = _versions()
    out: dict = {"versions": v, "cpu": _cpu_model(), "git": _git_rev(), "quick": args.quick,
                 "data_root": str(Path(args.data_root).resolve()), "sets": numbers,
                 "peers": {k: {"label": p.label, "defaults": p.defaults, "note": p.note}
                           for k, p in _PEERS.items()}}
    print("# ukf_orientation benchmark\n")
    print(f"_{time.strftime('%Y-%m-%d %H:%M')}, commit {out['git']}, {out['cpu']}, "
          f"{os.cpu_count()} CPUs; Python {v['python']}, numpy {v['numpy']}, "
          f"numba {v['numba']}, ahrs {v['ahrs']}, imufusion {v['imufusion']}"
          f"{'; --quick' if args.quick else ''}._\n")
    missing = [name for name, key in (("ahrs", "madgwick"), ("imufusion", "imufusion"))
               if key not in _PEERS]
    if missing:
        print(f"_Not installed, skipped: {', '.join(missing)}._\n")
    if "ahrs_ukf" not in _PEERS and "ahrs" not in missing:
        print("_ahrs has no UKF in this version; skipped._\n")
    notes = [f"{p.label}: {p.note}" for p in _PEERS.values() if p.note]
    if notes:
        print("Peer notes: " + "; ".join(notes) + ".\n")

    tuned = {}
    if "accuracy" in sections or "factory" in sections:
        tuned = section_accuracy(args, numbers, out, printing="accuracy" in sections)
        if "accuracy" not in sections:
            print("_(peers tuned on the datasheet calibration for the factory section; "
                  "accuracy table not requested)_\n")
    if "factory" in sections:
        section_factory(args, sets, numbers, tuned, out)
    if "cost" in sections:
        section_cost(args, sets, tuned, out)
    if "cost" in sections or "cost9d" in sections:
        section_cost_9d(args, out)

    total = time.perf_counter() - t_start
    out["total_s"] = total
    print(f"_Benchmark total: {total:.0f} s._")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2, default=_json_default))
        print(f"\n(JSON written to {args.json})")
    return 0


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


if __name__ == "__main__":
    sys.exit(main())
