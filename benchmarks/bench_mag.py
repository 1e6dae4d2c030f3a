#!/usr/bin/env python3
"""The 9-D benchmark: ours with the magnetometer against VQF 9D, ahrs Madgwick MARG and
imufusion with the magnetometer, on BROAD and on simulated magnetic disturbances.

Prints markdown tables (``--write-docs PATH`` writes them between ``<!-- BEGIN 9D
BENCHMARK -->`` and ``<!-- END 9D BENCHMARK -->``) and a JSON of every figure
(``--json``). Nothing here asserts anything about timing.

Sections (``--sections broad,loto,sim``; default all):

broad
    BROAD's twelve trials (``../shared/data/broad`` or ``--broad DIR``). Metric: BROAD's
    total orientation error ``2·acos(|e_w|)`` of ``e = q_est ⊗ q_trueᶜ`` and its heading
    part ``2·atan(|e_z / e_w|)``, RMS over the ``movement`` samples with known truth,
    degrees, **no heading alignment** for any filter. Why none is needed: BROAD's truth
    frame is ENU with the horizontal magnetic field along +y (over the first rest of each
    trial the field seen through the truth lies within 0.2–0.8° of +y: the "field azimuth"
    column), which is the world frame every filter here gives from the field (ours:
    magnetic north along +y; VQF 9D and imufusion (``CONVENTION_ENU``) likewise; ahrs
    Madgwick MARG's NWU output turned by Rz(+90°), see ``peers.py``). Ours at the defaults
    (``--params`` overrides), each peer at its best grid point (``peers.available_peers_9d``,
    the lowest mean total over the twelve trials; in-sample) and at its library defaults;
    per trial, per motion class, mean; ours / VQF 9D; the magnet trials (30, 32, 34, 36)
    against VQF 9D. The peers start from the first accelerometer + magnetometer sample
    (``peers.initial_attitude_9d``; VQF initialises itself), ours from its own first
    magnetometer sample.
loto
    Ours out of sample: a small physical grid of the magnetometer parameters
    (``mag_heading_noise`` × ``mag_norm_tolerance`` × ``mag_dip_tolerance`` ×
    ``mag_innovation_tolerance`` × ``mag_disturbance_time``); for each
    trial the point with the lowest mean total on the other eleven is scored on it
    (leave-one-trial-out), next to the defaults and the grid's in-sample best.
sim
    Simulated disturbances: the simulator's ``aktos`` IMU (BROAD's sensor model) on the
    motion classes ``slow``, ``translation``, ``rests``, ``drive`` (60 s, seeds 1–2) with a
    magnetometer like BROAD's (44 µT, 69° dip, 0.3 µT noise per sample, a residual hard iron
    of ~2 µT) and steel near the path: a world-frame field added for 10 s (25–35 s, 1 s
    ramps), strong (15 µT: the norm moves ~25 %) or weak (5 µT: hard to see in the norm).
    Heading RMSE after the first rest, and over the 15 s after the disturbance (the
    recovery); ours at the defaults and at the LOTO grid's points (the same values on the
    simulator), the peers at their BROAD best points.

Every (filter, parameters, trial or run) result is cached in ``out/bench_mag_cache.json``
(``--cache ''`` for none), keyed by the data's digest and the code that ran.

    .venv/bin/python benchmarks/bench_mag.py [--sections broad,loto,sim] [--quick] [--jobs 2]
        [--params JSON] [--write-docs PATH] [--json out/bench_mag.json]

BROAD: D. Laidig, M. Caruso, A. Cereatti, T. Seel, *BROAD — A Benchmark for Robust Inertial
Orientation Estimation*, Data 6(7), 2021, doi:10.3390/data6070072, CC BY 4.0.
"""
from __future__ import annotations

import argparse
import inspect
import itertools
import json
import math
import multiprocessing as mp
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

import peers as peerlib  # noqa: E402
from bench_real import (BROAD_SOURCE, Cache, _code_digest_ours, _digest,  # noqa: E402
                        _lib_version, md_table, write_docs)

from ukf_orientation.core import quaternion as quat  # noqa: E402
from ukf_orientation.core.data import broad  # noqa: E402
from ukf_orientation.core.data.evaluation import broad_metrics  # noqa: E402
from ukf_orientation.core.filter.params import FilterParams  # noqa: E402
from ukf_orientation.core.filter.ukf import estimate  # noqa: E402

SECTIONS = ("broad", "loto", "sim")
MAGNET_TRIALS = (30, 32, 34, 36)
OURS = "ours"
PEER_KEYS = ("vqf9", "madgwick_marg", "imufusion9")
BEGIN = "<!-- BEGIN 9D BENCHMARK -->"
END = "<!-- END 9D BENCHMARK -->"
_LIBS = {"vqf9": "vqf", "madgwick_marg": "ahrs", "imufusion9": "imufusion"}

#: ours' leave-one-trial-out grid: physical values a generic calibrated sensor could have.
LOTO_GRID = {"mag_heading_noise": (0.07, 0.1, 0.15, 0.2),
             "mag_norm_tolerance": (0.04, 0.08, 0.12),
             "mag_dip_tolerance": (0.05, 0.1),
             "mag_innovation_tolerance": (2.0, 3.0),
             "mag_disturbance_time": (5.0, 10.0)}
LOTO_GRID_QUICK = {"mag_heading_noise": (0.07, 0.1, 0.15)}

SIM_MOTIONS = ("slow", "translation", "rests", "drive")
SIM_SEEDS = (1, 2)
SIM_DURATION = 60.0
SIM_REST = 3.0
SIM_DIST = (25.0, 35.0)
SIM_SCENARIOS = {"steel 15 µT": (12e-6, -6e-6, 6e-6), "steel 5 µT": (4e-6, -2e-6, 2e-6)}

_TRIALS: dict[str, broad.BroadTrial] = {}
_PEERS: dict[str, peerlib.Peer] = {}
_SIM: dict[str, dict] = {}
_DIGESTS: dict[str, str] = {}


def field_azimuth_deg(t: broad.BroadTrial) -> float:
    """Azimuth of the horizontal field seen through the truth over the first rest, degrees
    from world +y (positive towards −x, i.e. anticlockwise seen from above)."""
    r = t.first_rest()
    ok = np.isfinite(t.mag[r]).all(axis=1) & t.truth_valid[r]
    mw = quat.rotate(t.quat[r][ok], t.mag[r][ok]).mean(axis=0)
    return math.degrees(math.atan2(-mw[0], mw[1]))


def _fmt(v, digits: int = 2) -> str:
    return "—" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def _grid(axes: dict) -> list[dict]:
    names = list(axes)
    return [dict(zip(names, v)) for v in itertools.product(*axes.values())]


# ---- runs ----------------------------------------------------------------------------------
def _data(kind: str, label: str):
    """(ts, accel, gyro, mag T, truth, mask) of a BROAD trial or a simulated run."""
    if kind == "broad":
        t = _TRIALS[label]
        return (t.ts, np.ascontiguousarray(t.accel, dtype=np.float64),
                np.ascontiguousarray(t.gyro, dtype=np.float64),
                np.ascontiguousarray(t.mag, dtype=np.float64) * 1e-6, t.quat, t.movement)
    r = _SIM[label]
    return r["ts"], r["accel"], r["gyro"], r["mag"], r["truth"], r["mask"]


def _task(task):
    kind, who, params, label = task
    ts, accel, gyro, mag, truth, mask = _data(kind, label)
    c0 = time.process_time()
    res: dict = {}
    try:
        if who == OURS:
            q = estimate(ts, accel, gyro, params=FilterParams(**params), mag=mag)
        else:
            q0 = peerlib.initial_attitude_9d(accel[0], mag[0])
            q = _PEERS[who].run(ts, accel, gyro, mag, q0, **params)
        res.update(broad_metrics(q, truth, mask).as_dict())
        if kind == "sim":
            after = _SIM[label]["after"]
            res["heading_after"] = broad_metrics(q, truth, after).heading
            res["heading_during"] = broad_metrics(q, truth, _SIM[label]["during"]).heading
    except Exception as exc:  # noqa: BLE001 - a peer that blows up is reported, not fatal
        res["error"] = (str(exc).splitlines() or [type(exc).__name__])[0]
    res["cpu_s"] = time.process_time() - c0
    return task, res


class Runner:
    def __init__(self, cache: Cache, jobs: int) -> None:
        self.cache, self.jobs = cache, jobs
        self.code = {OURS: _code_digest_ours()}
        for k, p in _PEERS.items():
            self.code[k] = _digest((inspect.getsource(p.run)
                                    + _lib_version(_LIBS[k])).encode())
        self.results: dict = {}

    def _key(self, task) -> str:
        kind, who, params, label = task
        dig = _SIM[label]["digest"] if kind == "sim" else _DIGESTS[label]
        return json.dumps([kind, who, params, label, dig, self.code[who]], sort_keys=True)

    def run(self, tasks) -> None:
        todo = []
        for t in tasks:
            hit = self.cache.get(self._key(t))
            if hit is not None:
                self.results[self._rk(t)] = hit
            else:
                todo.append(t)
        w = {k: p.weight for k, p in _PEERS.items()}
        todo.sort(key=lambda t: -w.get(t[1], 0.05))
        if todo:
            print(f"_(running {len(todo)} filter runs, {len(tasks) - len(todo)} cached)_",
                  file=sys.stderr, flush=True)

        def store(task, res):
            self.cache.put(self._key(task), res)
            self.results[self._rk(task)] = res
        if self.jobs <= 1 or len(todo) <= 1:
            for t in todo:
                store(*_task(t))
        else:
            with mp.get_context("fork").Pool(self.jobs) as pool:
                for task, res in pool.imap_unordered(_task, todo):
                    store(task, res)
        self.cache.save()

    @staticmethod
    def _rk(task):
        kind, who, params, label = task
        return (kind, who, json.dumps(params, sort_keys=True), label)

    def per(self, kind, who, params, labels) -> dict | None:
        out = {}
        for lab in labels:
            r = self.results.get((kind, who, json.dumps(params, sort_keys=True), lab))
            if r is None or "error" in r:
                return None
            out[lab] = r
        return out


def _mean(per: dict | None, what: str = "total", labels=None) -> float:
    if not per:
        return float("inf")
    labels = labels or list(per)
    return float(np.mean([per[lab][what] for lab in labels]))


# ---- BROAD -----------------------------------------------------------------------------------
def _peer_points(quick: bool) -> dict[str, list[dict]]:
    pts = {}
    for k, p in _PEERS.items():
        g = list(p.quick_grid if quick else p.grid)
        if p.defaults not in g:
            g.append(dict(p.defaults))
        pts[k] = g
    return pts


def section_broad(args, runner: Runner, out: dict, ours_params: dict) -> dict:
    trials = list(_TRIALS.values())
    labels = [t.label for t in trials]
    points = _peer_points(args.quick)
    tasks = [("broad", OURS, ours_params, lab) for lab in labels]
    tasks += [("broad", k, prm, lab) for k, pts in points.items() for prm in pts
              for lab in labels]
    runner.run(tasks)
    ours = runner.per("broad", OURS, ours_params, labels)
    best, default, grids = {}, {}, {}
    for k, pts in points.items():
        scored = [(prm, runner.per("broad", k, prm, labels)) for prm in pts]
        ok = [(prm, per) for prm, per in scored if per is not None]
        best[k] = min(ok, key=lambda r: _mean(r[1]))
        default[k] = (_PEERS[k].defaults, runner.per("broad", k, _PEERS[k].defaults, labels))
        grids[k] = sorted((_mean(per), prm) for prm, per in ok)
    keys = [k for k in PEER_KEYS if k in best]
    vqf = best["vqf9"][1] if "vqf9" in best else None

    def cells(pick):
        vals = [pick(ours)] + [pick(best[k][1]) for k in keys]
        lo = min(vals)
        return [f"**{_fmt(v)}**" if v == lo else _fmt(v) for v in vals]

    def row(name, cls, labs, what):
        pick = lambda per: _mean(per, what, labs)  # noqa: E731
        r = [name, cls] + cells(pick)
        r.append(_fmt(pick(ours) / pick(vqf)) if vqf else "—")
        return r

    names = [_PEERS[k].label for k in keys]
    header = ["trial", "motion class", "ours"] + [f"{n} (best)" for n in names] + ["ours / VQF 9D"]
    align = "ll" + "r" * (len(keys) + 2)
    tables = {}
    for what in ("total", "heading"):
        rows = [row(t.label[:2], t.motion_class, [t.label], what) for t in trials]
        rows.append(row(f"**mean, {len(labels)} trials**", "", labels, what))
        tables[what] = md_table(header, rows, align)
    classes: dict[str, list[str]] = {}
    for t in trials:
        classes.setdefault(t.motion_class, []).append(t.label)
    crow = [row(f"{c} ({len(labs)})", "", labs, "total") for c, labs in classes.items()]
    crow.append(row(f"**mean, {len(labels)} trials**", "", labels, "total"))
    class_table = md_table(["motion class (trials)", ""] + header[2:], crow, align)
    ratios = {lab: ours[lab]["total"] / vqf[lab]["total"] for lab in labels} if vqf else {}
    magnet = [lab for lab in labels if int(lab[:2]) in MAGNET_TRIALS]
    magnet_worse = [lab[:2] for lab in magnet if ratios and ratios[lab] > 1.0]
    above2 = [lab[:2] for lab, r in ratios.items() if r > 2.0]
    az = {t.label: field_azimuth_deg(t) for t in trials}
    drows = [[t.label[:2]] + [_fmt(default[k][1][t.label]["total"]) if default[k][1] else "—"
                              for k in keys] for t in trials]
    drows.append([f"**mean, {len(labels)} trials**"] + [_fmt(_mean(default[k][1])) for k in keys])
    default_table = md_table(["trial"] + [f"{n} (library defaults)" for n in names], drows)
    grows = [[_PEERS[k].label, str(len(points[k])),
              f"{peerlib.format_params(_PEERS[k].defaults)}: {_fmt(_mean(default[k][1]))}",
              f"{peerlib.format_params(best[k][0])}: **{_fmt(_mean(best[k][1]))}**",
              f"{_fmt(grids[k][0][0])} – {_fmt(grids[k][-1][0])}", _PEERS[k].note]
             for k in keys]
    grid_table = md_table(["filter", "grid points", "library defaults: mean total",
                           "best: mean total", "range of means", "note"], grows, "lrllll")
    mo, mv = _mean(ours), _mean(vqf)
    ours_txt = ("the defaults (`FilterParams()`)" if ours_params == asdict(FilterParams())
                else "`--params` " + args.params)
    text = "\n".join([
        "#### BROAD, 9-D: total and heading RMSE with the magnetometer", "",
        "BROAD's total orientation error `2·acos(|e_w|)` (heading included) in degrees, RMS "
        "over the `movement` samples, **no heading alignment**: BROAD's truth frame is ENU "
        "with magnetic north along +y (the field seen through the truth over each trial's "
        f"first rest lies {min(abs(v) for v in az.values()):.1f}–"
        f"{max(abs(v) for v in az.values()):.1f}° from +y), the frame every filter here "
        f"produces from the field. Ours at {ours_txt}; each peer at its best grid point over "
        "the twelve trials (in-sample); the peers start from the first accelerometer + "
        "magnetometer sample (VQF initialises itself).", "",
        tables["total"], "",
        "Heading RMSE (`2·atan(|e_z/e_w|)`), same runs:", "", tables["heading"], "",
        "Per motion class (total, mean over its trials):", "", class_table, "",
        f"Mean total: ours {_fmt(mo)}°, VQF 9D {_fmt(mv)}° ({mo / mv:.2f}×; target ≤ 0.9×); "
        f"trials above 2× VQF 9D: {', '.join(above2) or 'none'}; magnet-disturbed trials "
        f"(30, 32, 34, 36) worse than VQF 9D: {', '.join(magnet_worse) or 'none'} ("
        + ", ".join(f"{lab[:2]} {ratios[lab]:.2f}×" for lab in magnet) + ").", "",
        "Peers at their library defaults (total):", "", default_table, "",
        "Tuning grids (`peers.available_peers_9d`" + (", quick" if args.quick else "") + "):",
        "", grid_table, "",
        f"_{BROAD_SOURCE}._"])
    print(text + "\n")
    out["broad"] = {"ours_params": ours_params, "ours": ours, "field_azimuth_deg": az,
                    "peers_best": {k: {"params": best[k][0], "per_trial": best[k][1],
                                       "mean": _mean(best[k][1])} for k in keys},
                    "peers_default": {k: {"params": default[k][0], "per_trial": default[k][1],
                                          "mean": _mean(default[k][1])} for k in keys},
                    "grids": {k: [{"mean": m, "params": p} for m, p in grids[k]] for k in keys},
                    "mean": {"ours": mo, "vqf9d": mv}, "ours_vs_vqf9d": ratios,
                    "magnet_worse": magnet_worse, "above_2x": above2, "text": text}
    return {k: best[k][0] for k in keys}


# ---- leave one trial out -------------------------------------------------------------------
def section_loto(args, runner: Runner, out: dict, ours_params: dict) -> list[dict]:
    labels = list(_TRIALS)
    grid = _grid(LOTO_GRID_QUICK if args.quick else LOTO_GRID)
    pts = [dict(ours_params, **g) for g in grid]
    runner.run([("broad", OURS, p, lab) for p in pts for lab in labels])
    pers = [runner.per("broad", OURS, p, labels) for p in pts]
    defaults = runner.per("broad", OURS, ours_params, labels)
    if defaults is None:
        runner.run([("broad", OURS, ours_params, lab) for lab in labels])
        defaults = runner.per("broad", OURS, ours_params, labels)
    vqf = out.get("broad", {}).get("peers_best", {}).get("vqf9", {}).get("per_trial")
    held, chosen = {}, {}
    for lab in labels:
        others = [x for x in labels if x != lab]
        i = min(range(len(pts)), key=lambda j: _mean(pers[j], "total", others))
        held[lab] = pers[i][lab]
        chosen[lab] = grid[i]
    ib = min(range(len(pts)), key=lambda j: _mean(pers[j]))
    rows = []
    for lab in labels:
        v = vqf[lab]["total"] if vqf else float("nan")
        rows.append([lab[:2], _TRIALS[lab].motion_class, _fmt(defaults[lab]["total"]),
                     _fmt(held[lab]["total"]),
                     ", ".join(f"{v_:g}" for v_ in chosen[lab].values()), _fmt(v),
                     _fmt(held[lab]["total"] / v)])
    mv = _mean(vqf) if vqf else float("nan")
    m_def, m_loto, m_best = _mean(defaults), _mean(held), _mean(pers[ib])
    rows.append(["**mean**", "", f"**{_fmt(m_def)}**", f"**{_fmt(m_loto)}**", "",
                 _fmt(mv), _fmt(m_loto / mv)])
    axes = LOTO_GRID_QUICK if args.quick else LOTO_GRID
    table = md_table(["trial", "motion class", "ours, defaults (in-sample)",
                      "ours, leave-one-trial-out", "its point (" + ", ".join(axes) + ")",
                      "VQF 9D (best)", "LOTO / VQF 9D"], rows, "llrrlrr")
    ranking = sorted(range(len(pts)), key=lambda j: _mean(pers[j]))[:5]
    rank_txt = "; ".join(f"{', '.join(f'{k}={v:g}' for k, v in grid[j].items())}: "
                         f"{_fmt(_mean(pers[j]))}" for j in ranking)
    text = "\n".join([
        "#### BROAD, 9-D: ours out of sample (leave one trial out)", "",
        f"Grid {' × '.join(f'`{k}` {v}' for k, v in axes.items())} ({len(grid)} points); "
        "for each trial the point with the lowest mean total on the other eleven, scored on "
        "it. Total RMSE in degrees as above.", "", table, "",
        f"Mean total: defaults {_fmt(m_def)}° (in-sample, {m_def / mv:.2f}× VQF 9D), "
        f"leave-one-trial-out {_fmt(m_loto)}° ({m_loto / mv:.2f}×), the grid's in-sample "
        f"best {_fmt(m_best)}° ({m_best / mv:.2f}×). Best five points in-sample: {rank_txt}."])
    print(text + "\n")
    out["loto"] = {"grid": axes, "defaults": defaults, "held_out": held,
                   "chosen": chosen, "mean": {"defaults": m_def, "loto": m_loto,
                                              "in_sample_best": m_best, "vqf9d": mv},
                   "in_sample_best": grid[ib], "text": text}
    # the distinct points chosen by some fold: the ones to check on the simulator
    seen = []
    for c in chosen.values():
        if c not in seen:
            seen.append(c)
    return seen


# ---- simulated disturbances ------------------------------------------------------------------
def _make_sim(quick: bool) -> list[str]:
    from ukf_orientation.core.sim.magnetometer import Disturbance, MagSpec, sample_mag
    from ukf_orientation.core.sim.motions import motion
    from ukf_orientation.core.sim.sensors import sample_imu, sensor

    files = sorted((REPO / "ukf_orientation" / "core" / "sim").glob("*.py"))
    code = _digest(b"".join(f.read_bytes() for f in files))
    labels = []
    seeds = SIM_SEEDS[:1] if quick else SIM_SEEDS
    for scen, fld in SIM_SCENARIOS.items():
        for name in SIM_MOTIONS:
            for seed in seeds:
                traj = motion(name, SIM_DURATION, seed=seed, rest=SIM_REST)
                rec = sample_imu(traj, sensor("aktos"), seed=seed)
                dt = float(np.median(np.diff(rec.ts)))
                spec = MagSpec(field_norm=44e-6, dip_deg=69.0, noise_density=0.3e-6 * math.sqrt(dt),
                               hard_iron=(1.5e-6, -1.0e-6, 0.8e-6),
                               disturbances=(Disturbance(SIM_DIST[0], SIM_DIST[1], fld,
                                                         ramp=1.0),))
                ms = sample_mag(rec.ts, rec.orientation, spec, seed=seed)
                lab = f"{scen}|{name}|{seed}"
                _SIM[lab] = {"ts": rec.ts, "accel": rec.accel, "gyro": rec.gyro, "mag": ms.mag,
                             "truth": rec.orientation, "mask": rec.ts >= SIM_REST,
                             "during": (rec.ts >= SIM_DIST[0]) & (rec.ts < SIM_DIST[1]),
                             "after": (rec.ts >= SIM_DIST[1]) & (rec.ts < SIM_DIST[1] + 15.0),
                             "digest": _digest((code + repr(spec) + lab).encode())}
                labels.append(lab)
    return labels


def section_sim(args, runner: Runner, out: dict, ours_params: dict, peer_best: dict,
                extra_points: list[dict]) -> None:
    labels = _make_sim(args.quick)
    ours_pts = [ours_params] + [dict(ours_params, **p) for p in extra_points
                                if dict(ours_params, **p) != ours_params]
    tasks = [("sim", OURS, p, lab) for p in ours_pts for lab in labels]
    tasks += [("sim", k, prm, lab) for k, prm in peer_best.items() for lab in labels]
    runner.run(tasks)
    keys = [k for k in PEER_KEYS if k in peer_best]
    ours = runner.per("sim", OURS, ours_params, labels)
    pp = {k: runner.per("sim", k, peer_best[k], labels) for k in keys}
    rows = []
    for scen in SIM_SCENARIOS:
        for name in SIM_MOTIONS + ("**all**",):
            labs = [lab for lab in labels if lab.startswith(scen + "|")
                    and (name == "**all**" or lab.split("|")[1] == name)]
            for what, title in (("heading", "after the first rest"),
                                ("heading_during", "during the disturbance"),
                                ("heading_after", "15 s after it")):
                if what != "heading" and name != "**all**":
                    continue
                vals = [_mean(ours, what, labs)] + [_mean(pp[k], what, labs) for k in keys]
                lo = min(vals)
                rows.append([scen, name, title] + [f"**{_fmt(v)}**" if v == lo else _fmt(v)
                                                    for v in vals])
    header = ["disturbance", "motion", "heading RMSE"] + ["ours"] + \
             [_PEERS[k].label for k in keys]
    table = md_table(header, rows, "lll" + "r" * (len(keys) + 1))
    xrows = []
    for p in ours_pts:
        per = runner.per("sim", OURS, p, labels)
        diff = {k: v for k, v in p.items() if ours_params.get(k) != v}
        xrows.append([", ".join(f"{k}={v:g}" for k, v in diff.items()) or "defaults"]
                     + [_fmt(_mean(per, "heading", [lab for lab in labels
                                                    if lab.startswith(s + "|")]))
                        for s in SIM_SCENARIOS])
    xtable = md_table(["ours"] + [f"{s}: heading" for s in SIM_SCENARIOS], xrows)
    text = "\n".join([
        "#### Simulated magnetic disturbances", "",
        f"The simulator's `aktos` IMU, motions {', '.join(SIM_MOTIONS)} ({SIM_DURATION:g} s, "
        f"seeds {', '.join(map(str, SIM_SEEDS[:1] if args.quick else SIM_SEEDS))}), a "
        "magnetometer like BROAD's (44 µT, dip 69°, 0.3 µT noise per sample, hard iron "
        "(1.5, −1.0, 0.8) µT not calibrated away) and steel near the path: a world-frame "
        f"field added from {SIM_DIST[0]:g} to {SIM_DIST[1]:g} s with 1 s ramps. Heading RMSE "
        "in degrees, no alignment (the world is ENU with magnetic north along +y for all); "
        "ours at the defaults, each peer at its BROAD best point (not tuned here).", "",
        table, "",
        "Ours with the points the leave-one-trial-out folds chose (mean heading RMSE after "
        "the first rest, all motions):", "", xtable])
    print(text + "\n")
    out["sim"] = {"ours": ours, "peers": pp, "peer_params": peer_best,
                  "ours_points": [{"params": p, "per": runner.per("sim", OURS, p, labels)}
                                  for p in ours_pts], "text": text}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections", default=",".join(SECTIONS))
    ap.add_argument("--broad", type=Path, default=REPO.parent / "shared" / "data" / "broad")
    ap.add_argument("--params", default="{}", help="JSON overrides of FilterParams for ours")
    ap.add_argument("--quick", action="store_true", help="reduced grids and seeds")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--cache", default=str(REPO / "out" / "bench_mag_cache.json"))
    ap.add_argument("--json", type=Path, default=REPO / "out" / "bench_mag.json")
    ap.add_argument("--write-docs", metavar="PATH")
    args = ap.parse_args(argv)
    sections = [s.strip() for s in args.sections.split(",") if s.strip()]
    bad = [s for s in sections if s not in SECTIONS]
    if bad:
        ap.error(f"unknown section(s) {', '.join(bad)}; choose from {', '.join(SECTIONS)}")
    ours_params = asdict(FilterParams(**json.loads(args.params)))
    t0 = time.perf_counter()
    _PEERS.update({p.key: p for p in peerlib.available_peers_9d()})
    for p in broad.trial_paths(args.broad):
        t = broad.load_trial(p)
        _TRIALS[t.label] = t
        _DIGESTS[t.label] = _digest(p.read_bytes())
    first = next(iter(_TRIALS.values()))
    estimate(first.ts[:50], first.accel[:50], first.gyro[:50], mag=first.mag[:50] * 1e-6)
    runner = Runner(Cache(Path(args.cache) if args.cache else None), args.jobs)
    out: dict = {"sections": sections, "quick": args.quick, "params": args.params}
    print("# ukf_orientation 9-D benchmark\n")
    docs = []
    peer_best = {k: p.defaults for k, p in _PEERS.items()}
    if "broad" in sections or "loto" in sections or "sim" in sections:
        peer_best = section_broad(args, runner, out, ours_params)
        docs.append(out["broad"]["text"])
    extra = []
    if "loto" in sections:
        extra = section_loto(args, runner, out, ours_params)
        docs.append(out["loto"]["text"])
    if "sim" in sections:
        section_sim(args, runner, out, ours_params, peer_best, extra)
        docs.append(out["sim"]["text"])
    out["wall_s"] = time.perf_counter() - t0
    print(f"_{out['wall_s']:.0f} s wall, {args.jobs} worker(s)._")
    if args.write_docs:
        write_docs(args.write_docs, "\n\n".join(docs), BEGIN, END)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({k: v for k, v in out.items()}, indent=1,
                                        default=lambda o: o.tolist() if hasattr(o, "tolist")
                                        else str(o)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
