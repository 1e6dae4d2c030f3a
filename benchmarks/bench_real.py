#!/usr/bin/env python3
"""The real-data benchmark: the orientation UKF against standard filters on real IMUs.

Prints markdown tables (and writes them between ``<!-- BEGIN REAL-DATA BENCHMARK -->`` and
``<!-- END REAL-DATA BENCHMARK -->`` into ``--write-docs PATH``) and a JSON of every figure.
Nothing here asserts anything about timing.

Sections (``--sections broad,ese650,sim``; default all):

broad
    The BROAD trials (``../shared/data/broad`` or ``--broad DIR``; skipped with a note when
    absent): a factory-calibrated myon aktos-t at 285.7 Hz against OptiTrack. Metric: the
    dataset's inclination RMSE over the ``movement`` samples, degrees, no heading alignment
    (``evaluation.broad_metrics``). Ours at the generic defaults (``FilterParams()``;
    ``--params '{"name": value}'`` overrides, for experiments) against VQF, ahrs Madgwick,
    Mahony, EKF and imufusion, each at its best grid point over the twelve trials (the grids
    of ``peers.py``, widened where the best point sits on an edge: up to ``--widen`` rounds)
    and at its library defaults. Per trial, per motion class, the mean; ours / VQF per
    trial and the trials above 2× VQF; the NEES of our published covariance with heading
    excluded (``evaluation.inclination_nees`` / 2: 1 = honest). Every (filter, parameters,
    trial) result is cached in ``out/bench_real_cache.json`` (``--cache``), keyed also by
    the trial file's digest and the filter's code, so a new ``--params`` re-runs only ours.
ese650
    The ESE650 sets 1–6 against Vicon as ``bench_filter.py`` scores them (datasheet
    calibration + rest biases, and the leave-one-out factory calibration; ours with the
    ``ese650`` profile; the peers at their best grid point on the same sets); the tilt
    (inclination) RMS is taken into the summary.
sim
    The simulator's summary rows: ``bench_sim.py``'s quick path (seed 4, 20 s per run,
    every motion class and rate per sensor model, the peers' quick grids). Ours at the
    generic defaults (with ``--params``), the ESE650-like board also with its profile.

``--quick``: the peers' reduced grids on BROAD (no widening) and on ESE650.

    .venv/bin/python benchmarks/bench_real.py [--sections broad] [--quick] [--jobs 2]
        [--params '{"velocity_std": 0.5}'] [--write-docs out/real.md] [--json out/real.json]

BROAD: D. Laidig, M. Caruso, A. Cereatti, T. Seel, *BROAD — A Benchmark for Robust Inertial
Orientation Estimation*, Data 6(7), 2021, doi:10.3390/data6070072, CC BY 4.0.

Units: the filters get SI data (s, m/s², rad/s); errors are in degrees. Quaternions are
body→world, scalar-first, as everywhere in the core (BROAD's truth: IMU → ENU; the 6-D
estimates have their own heading, which the inclination metric ignores).
"""
from __future__ import annotations

import argparse
import contextlib
import hashlib
import inspect
import io
import json
import math
import multiprocessing as mp
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

import peers as peerlib  # noqa: E402

from ukf_orientation.core.atomic import atomic_open  # noqa: E402
from ukf_orientation.core.data import broad  # noqa: E402
from ukf_orientation.core.data.evaluation import broad_metrics, inclination_nees  # noqa: E402
from ukf_orientation.core.filter.params import FilterParams  # noqa: E402
from ukf_orientation.core.filter.ukf import estimate, initial_attitude  # noqa: E402

__all__ = ["main"]

SECTIONS = ("broad", "ese650", "sim")
PEER_KEYS = ("vqf", "madgwick", "mahony", "ekf", "imufusion")
OURS = "ours"
BEGIN = "<!-- BEGIN REAL-DATA BENCHMARK -->"
END = "<!-- END REAL-DATA BENCHMARK -->"
BROAD_SOURCE = ("BROAD: D. Laidig, M. Caruso, A. Cereatti, T. Seel, *BROAD — A Benchmark "
                "for Robust Inertial Orientation Estimation*, Data 6(7), 2021, "
                "doi:10.3390/data6070072; licence CC BY 4.0 (figures computed here on 12 "
                "of its trials)")
ESE650_SOURCE = ("ESE650: the UPenn ESE650 project-2 recordings (IMU + Vicon, sets 1–6), "
                 "see `../shared/docs/ese650-data.md`")


# ---- small helpers ---------------------------------------------------------------------------
def md_table(header: list[str], rows: list[list[str]], align: str | None = None) -> str:
    align = align or ("l" + "r" * (len(header) - 1))
    sep = ["---:" if a == "r" else ":---" for a in align]
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join(sep) + " |"]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


def _digest(data: bytes) -> str:
    return hashlib.sha1(data).hexdigest()[:12]


def _code_digest_ours() -> str:
    """The filter's code: a rewrite of the model invalidates our cached results."""
    files = sorted((REPO / "ukf_orientation" / "core" / "filter").glob("*.py"))
    return _digest(b"".join(f.read_bytes() for f in files))


def _lib_version(mod: str) -> str:
    try:
        from importlib.metadata import version
        return version(mod)
    except Exception:  # noqa: BLE001 - a version is only part of a cache key
        return "?"


_LIBS = {"vqf": "vqf", "madgwick": "ahrs", "mahony": "ahrs", "ekf": "ahrs",
         "imufusion": "imufusion"}


def _cpu() -> float:
    """CPU seconds of this process and of its finished children (the worker pools)."""
    import resource

    a, b = (resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def _fmt(v: float, digits: int = 2) -> str:
    return "—" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def _round_sig(v: float, sig: int = 2) -> float:
    if v == 0 or not math.isfinite(v):
        return v
    return float(f"{v:.{sig}g}")


def write_json(path: str | Path, data) -> None:
    """``data`` as JSON at ``path`` (folders created, written atomically); numpy scalars
    and arrays as numbers and lists."""
    def default(o):
        if isinstance(o, (np.floating, np.integer, np.bool_)):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
        raise TypeError(type(o).__name__)

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "w") as fh:
        json.dump(data, fh, indent=1, default=default)


def write_docs(path: str | Path, text: str, begin: str = BEGIN, end: str = END) -> None:
    """``text`` between ``begin`` and ``end`` in ``path``: replaced where the markers are,
    appended (with them) where they are not, the file created if missing."""
    path = Path(path)
    block = f"{begin}\n{text.strip()}\n{end}"
    if path.exists():
        old = path.read_text()
        if begin in old and end in old and old.index(begin) < old.index(end):
            new = old[:old.index(begin)] + block + old[old.index(end) + len(end):]
        else:
            new = old.rstrip("\n") + "\n\n" + block + "\n"
    else:
        path.parent.mkdir(parents=True, exist_ok=True)
        new = block + "\n"
    with atomic_open(path, "w") as fh:
        fh.write(new)


# ---- the result cache ------------------------------------------------------------------------
class Cache:
    """``{key: result}`` in a JSON file; a key names the filter, its parameters, the trial
    (with its file's digest) and the code that ran (our filter's sources, a peer's adapter
    and library version)."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self.data: dict[str, dict] = {}
        self.dirty = 0
        if path is not None and path.is_file():
            try:
                self.data = json.loads(path.read_text())
            except (OSError, ValueError):
                print(f"_(cache {path} unreadable: starting afresh)_\n")

    def get(self, key: str) -> dict | None:
        return self.data.get(key)

    def put(self, key: str, value: dict) -> None:
        self.data[key] = value
        self.dirty += 1
        if self.dirty >= 20:
            self.save()

    def save(self) -> None:
        if self.path is None or not self.dirty:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_open(self.path, "w") as fh:
            json.dump(self.data, fh)
        self.dirty = 0


# ---- BROAD -----------------------------------------------------------------------------------
@dataclass
class Trial:
    label: str
    number: int
    motion_class: str
    digest: str
    ts: np.ndarray
    accel: np.ndarray
    gyro: np.ndarray
    quat: np.ndarray
    movement: np.ndarray
    q0: np.ndarray = field(repr=False, default=None)


# Filled in by the parent before the worker pool forks.
_TRIALS: dict[str, Trial] = {}
_PEERS: dict[str, peerlib.Peer] = {}


def _load_broad(folder: Path) -> list[Trial]:
    out = []
    for p in broad.trial_paths(folder):
        t = broad.load_trial(p)
        out.append(Trial(t.label, t.number, t.motion_class, _digest(p.read_bytes()), t.ts,
                         np.ascontiguousarray(t.accel), np.ascontiguousarray(t.gyro), t.quat,
                         t.movement, initial_attitude(t.accel[0])))
    return out


def _broad_task(task):
    """Worker: one filter, one parameter set, one trial → the dataset's metrics."""
    who, params, label = task
    t = _TRIALS[label]
    c0 = time.process_time()
    res: dict = {}
    try:
        if who == OURS:
            q, cov = estimate(t.ts, t.accel, t.gyro, None, FilterParams(**params),
                              covariance=True)
            nees = inclination_nees(q, cov, t.quat)[t.movement & np.isfinite(t.quat).all(1)]
            res["nees2"] = float(np.mean(nees) / 2.0)
            res["nees2_median"] = float(np.median(nees) / 2.0)
        else:
            q = _PEERS[who].run(t.ts, t.accel, t.gyro, t.q0, **params)
        m = broad_metrics(q, t.quat, t.movement)
        res.update(m.as_dict())
    except Exception as exc:  # noqa: BLE001 - a peer that blows up is reported, not fatal
        res["error"] = (str(exc).splitlines() or [type(exc).__name__])[0]
    res["cpu_s"] = time.process_time() - c0
    return task, res


def _task_key(who: str, params: dict, trial: Trial, code: dict[str, str]) -> str:
    return json.dumps([who, params, trial.label, trial.digest, code[who]], sort_keys=True)


def _run_broad_tasks(tasks, cache: Cache, code, jobs: int) -> dict:
    """``{(who, params_json, label): result}`` for every task, from the cache or run."""
    out, todo = {}, []
    for who, params, label in tasks:
        k = _task_key(who, params, _TRIALS[label], code)
        hit = cache.get(k)
        if hit is not None:
            out[(who, json.dumps(params, sort_keys=True), label)] = dict(hit, cached=True)
        else:
            todo.append((who, params, label))
    weight = {k: p.weight for k, p in _PEERS.items()}
    todo.sort(key=lambda t: -weight.get(t[0], 0.1))

    def store(task, res):
        who, params, label = task
        cache.put(_task_key(who, params, _TRIALS[label], code), res)
        out[(who, json.dumps(params, sort_keys=True), label)] = dict(res, cached=False)

    if todo:
        print(f"_(running {len(todo)} filter runs of a trial, {len(tasks) - len(todo)} "
              f"from the cache)_", file=sys.stderr, flush=True)
    if jobs <= 1 or len(todo) <= 1:
        for t in todo:
            store(*_broad_task(t))
    else:
        with mp.get_context("fork").Pool(jobs) as pool:
            for task, res in pool.imap_unordered(_broad_task, todo):
                store(task, res)
    cache.save()
    return out


def _per_trial(results: dict, who: str, params: dict, labels: list[str]) -> dict | None:
    pj = json.dumps(params, sort_keys=True)
    per = {}
    for lab in labels:
        r = results.get((who, pj, lab))
        if r is None or "error" in r:
            return None
        per[lab] = r
    return per


def _mean(per: dict | None, what: str = "inclination") -> float:
    if not per:
        return float("inf")
    return float(np.mean([r[what] for r in per.values()]))


def _edges(points: list[dict], best: dict, floors: tuple[str, ...]) -> list[tuple[str, float]]:
    """New values for the parameters whose best value sits on an edge of the grid line
    through ``best`` (the points equal to it in every other parameter): one geometric step
    further out."""
    new = []
    for name, value in best.items():
        line = sorted({p[name] for p in points
                       if all(p.get(k) == v for k, v in best.items() if k != name)})
        if len(line) < 2 or not isinstance(value, (int, float)) or isinstance(value, bool):
            continue
        if value == line[0] and name not in floors and value > 0 and line[1] > 0:
            new.append((name, _round_sig(value * value / line[1])))
        elif value == line[-1] and value > 0 and line[-2] > 0:
            new.append((name, _round_sig(value * value / line[-2])))
    return new


def section_broad(args, out: dict) -> dict | None:
    folder = Path(args.broad)
    if not folder.is_dir():
        msg = (f"BROAD section skipped: no folder {folder} (give it with --broad DIR; the "
               f"trials are the dataset's NN_name.npz files)")
        print(f"## BROAD\n\n_{msg}_\n")
        out["broad"] = {"skipped": msg}
        return None
    t_start = time.perf_counter()
    trials = _load_broad(folder)
    _TRIALS.update({t.label: t for t in trials})
    labels = [t.label for t in trials]
    overrides = json.loads(args.params) if args.params else {}
    ours_params = asdict(FilterParams(**overrides))      # the full set: a key that moves
    code = {OURS: _code_digest_ours()}                    # with the defaults and the code
    for k, p in _PEERS.items():
        code[k] = _digest((inspect.getsource(p.run) + _lib_version(_LIBS[k])).encode())
    cache = Cache(Path(args.cache) if args.cache else None)
    estimate(trials[0].ts[:5], trials[0].accel[:5], trials[0].gyro[:5])    # compile once

    grid_key = "quick_grid" if args.quick else "grid"
    points: dict[str, list[dict]] = {}
    for k, p in _PEERS.items():
        pts = list(getattr(p, grid_key))
        if p.defaults not in pts:
            pts.append(dict(p.defaults))
        points[k] = pts
    tasks = [(OURS, ours_params, lab) for lab in labels]
    tasks += [(k, prm, lab) for k, pts in points.items() for prm in pts for lab in labels]
    results = _run_broad_tasks(tasks, cache, code, args.jobs)

    widened: dict[str, list[dict]] = {k: [] for k in _PEERS}
    rounds = 0 if args.quick else args.widen
    for _ in range(rounds):
        extra = []
        for k, p in _PEERS.items():
            if not p.tuned:
                continue
            best = min(points[k], key=lambda prm: _mean(_per_trial(results, k, prm, labels)))
            for name, v in _edges(points[k], best, p.floors):
                prm = dict(best, **{name: v})
                if prm not in points[k]:
                    points[k].append(prm)
                    widened[k].append(prm)
                    extra += [(k, prm, lab) for lab in labels]
        if not extra:
            break
        results.update(_run_broad_tasks(extra, cache, code, args.jobs))

    ours = _per_trial(results, OURS, ours_params, labels)
    if ours is None:
        err = next(r.get("error") for (w, _, _), r in results.items() if w == OURS
                   and "error" in r)
        raise SystemExit(f"ours failed on BROAD: {err}")
    best, default, grid_info = {}, {}, {}
    for k, p in _PEERS.items():
        scored = [(prm, _per_trial(results, k, prm, labels)) for prm in points[k]]
        ok = [(prm, per) for prm, per in scored if per is not None]
        bprm, bper = min(ok, key=lambda r: _mean(r[1]))
        best[k] = (bprm, bper)
        default[k] = (p.defaults, _per_trial(results, k, p.defaults, labels))
        edges_left = _edges(points[k], bprm, p.floors) if not args.quick else []
        cpu = sum(r["cpu_s"] for (w, _, _), r in results.items() if w == k)
        cpu_now = sum(r["cpu_s"] for (w, _, _), r in results.items()
                      if w == k and not r.get("cached"))
        grid_info[k] = {
            "points": len(points[k]), "failed": len(scored) - len(ok),
            "widened": widened[k], "still_on_edge": [n for n, _ in edges_left],
            "means": sorted(((_mean(per), prm) for prm, per in ok), key=lambda r: r[0]),
            "cpu_s": cpu, "cpu_s_this_run": cpu_now}
    ours_cpu = sum(r["cpu_s"] for (w, _, _), r in results.items() if w == OURS)

    # ---- tables ----
    names = [_PEERS[k].label for k in PEER_KEYS if k in _PEERS]
    keys = [k for k in PEER_KEYS if k in _PEERS]
    vqf = best.get("vqf", (None, None))[1]

    def row(label, cls, pick):
        vals = [pick(ours)] + [pick(best[k][1]) for k in keys]
        lo = min(vals)
        cells = [f"**{_fmt(v)}**" if v == lo else _fmt(v) for v in vals]
        ratio = pick(ours) / pick(vqf) if vqf else float("nan")
        nees = pick(ours, "nees2")
        return [label, cls] + cells + [_fmt(ratio), _fmt(nees)]

    def single(lab):
        return lambda per, what="inclination": per[lab][what]

    def over(labs):
        return lambda per, what="inclination": float(np.mean([per[x][what] for x in labs]))

    rows = [row(t.label, t.motion_class, single(t.label)) for t in trials]
    classes: dict[str, list[str]] = {}
    for t in trials:
        classes.setdefault(t.motion_class, []).append(t.label)
    class_rows = [row(f"{c} ({len(labs)})", "", over(labs)) for c, labs in classes.items()]
    mean_row = row(f"**mean, {len(labels)} trials**", "", over(labels))
    header = ["trial", "motion class", "ours"] + [f"{n} (best)" for n in names] + \
             ["ours / VQF", "ours NEES/2"]
    trial_table = md_table(header, rows + [mean_row], "ll" + "r" * (len(names) + 3))
    class_table = md_table(["motion class (trials)", ""] + header[2:], class_rows + [mean_row],
                           "ll" + "r" * (len(names) + 3))
    ratios = {lab: ours[lab]["inclination"] / vqf[lab]["inclination"] for lab in labels} \
        if vqf else {}
    above2 = [lab for lab, r in ratios.items() if r > 2.0]

    drows = []
    for t in trials:
        drows.append([t.label] + [_fmt(default[k][1][t.label]["inclination"])
                                  if default[k][1] else "—" for k in keys])
    drows.append([f"**mean, {len(labels)} trials**"]
                 + [_fmt(_mean(default[k][1])) for k in keys])
    default_table = md_table(["trial"] + [f"{n} (library defaults)" for n in names], drows)

    grows = []
    for k in keys:
        p, g = _PEERS[k], grid_info[k]
        means = [m for m, _ in g["means"]]
        grows.append([
            p.label, str(g["points"]) + (f" ({len(g['widened'])} widened)" if g["widened"] else ""),
            f"{peerlib.format_params(p.defaults)}: {_fmt(_mean(default[k][1]))}",
            f"{peerlib.format_params(best[k][0])}: **{_fmt(_mean(best[k][1]))}**",
            f"{_fmt(min(means))} – {_fmt(max(means))}",
            ", ".join(g["still_on_edge"]) or ("—" if not args.quick else "not searched"),
            f"{g['cpu_s']:.0f}"])
    grows.append(["ours", "1", "—", f"{'defaults' if not overrides else json.dumps(overrides)}: "
                  f"**{_fmt(_mean(ours))}**", "—", "—", f"{ours_cpu:.0f}"])
    grid_table = md_table(["filter", "grid points", "library defaults: mean", "best: mean",
                           "range of means", "best still on an edge", "CPU s (12 trials × points)"],
                          grows, "lrlllll")
    nees_vals = [ours[lab]["nees2"] for lab in labels]
    wall = time.perf_counter() - t_start
    ours_txt = ("the generic defaults (`FilterParams()`)" if not overrides else
                f"`FilterParams(**{json.dumps(overrides)})`")
    text = "\n".join([
        "#### BROAD: 12 trials of a calibrated IMU against optical truth",
        "",
        f"Inclination RMSE in degrees over the `movement` samples (the dataset's metric: "
        f"`2·acos(√(e_w² + e_z²))` of `e = q_est ⊗ q_trueᶜ`, no heading alignment, lost "
        f"truth skipped), a myon aktos-t at 285.7 Hz against OptiTrack. Ours at "
        f"{ours_txt}; each peer at its best grid point over the twelve trials "
        f"(in-sample for the peers; ours in-sample too: the defaults were chosen on these "
        f"trials and the simulator together, benchmarks/tune_defaults.py, whose "
        f"leave-one-trial-out figure is the out-of-sample one). NEES/2: the inclination NEES "
        f"of our published covariance with heading excluded, per degree of freedom "
        f"(1 = honest).",
        "",
        trial_table, "",
        "Per motion class (mean over its trials):", "",
        class_table, "",
        f"Ours / VQF: {', '.join(f'{lab[:2]} {r:.2f}' for lab, r in ratios.items())}; "
        f"trials above 2× VQF: {len(above2)}"
        + (f" ({', '.join(above2)})" if above2 else "") + f". NEES/2 of ours: mean "
        f"{np.mean(nees_vals):.2f}, median over trials {np.median(nees_vals):.2f}, range "
        f"{min(nees_vals):.2f} – {max(nees_vals):.2f}.",
        "",
        "Peers at their library defaults:", "",
        default_table, "",
        "Tuning grids (the grids of `benchmarks/peers.py`"
        + (", quick" if args.quick else f", widened up to {rounds} rounds where the best "
           f"point sat on an edge") + "):", "",
        grid_table, "",
        f"_{BROAD_SOURCE}._", "",
        f"_{len(results)} filter runs of a trial; this run {wall:.0f} s wall, {args.jobs} "
        f"worker(s); CPU per filter above (cached runs count their recorded CPU)._",
    ])
    print(text + "\n")
    out["broad"] = {
        "folder": str(folder.resolve()), "trials": {t.label: t.motion_class for t in trials},
        "ours_params": overrides, "ours": ours, "ours_cpu_s": ours_cpu,
        "peers_best": {k: {"params": best[k][0], "per_trial": best[k][1],
                           "mean": _mean(best[k][1])} for k in keys},
        "peers_default": {k: {"params": default[k][0], "per_trial": default[k][1],
                              "mean": _mean(default[k][1])} for k in keys},
        "grids": {k: {**grid_info[k], "means": [{"mean": m, "params": prm}
                                                for m, prm in grid_info[k]["means"]]}
                  for k in keys},
        "ours_vs_vqf": ratios, "above_2x_vqf": above2,
        "nees2_mean": float(np.mean(nees_vals)), "wall_s": wall, "text": text,
    }
    summary = {"ours": _mean(ours), **{k: _mean(best[k][1]) for k in keys}}
    return summary


# ---- ESE650 ----------------------------------------------------------------------------------
def section_ese650(args, out: dict) -> list | None:
    root = Path(args.data_root)
    if not (root / "vicon").is_dir():
        msg = f"ESE650 section skipped: no {root}/vicon (give the data root with --data-root)"
        print(f"## ESE650\n\n_{msg}_\n")
        out["ese650"] = {"skipped": msg}
        return None
    import bench_filter as bf
    from ukf_orientation.core.data.calibration import Calibration
    from ukf_orientation.core.data.datasets import find_sets

    t0 = time.perf_counter()
    c0 = _cpu()
    bf._PEERS.clear()
    bf._PEERS.update({k: _PEERS[k] for k in PEER_KEYS if k in _PEERS})
    ds = find_sets(root, with_vicon=True)
    sets = [(s.number, s.imu(), s.vicon()) for s in ds]
    numbers = [n for n, _, _ in sets]
    bf._DATA["datasheet"] = [bf.prepare(n, imu, vi, Calibration.from_rest(imu.counts, imu.ts))
                             for n, imu, vi in sets]
    ns = argparse.Namespace(quick=args.quick, jobs=args.jobs)
    res: dict = {}
    log = io.StringIO()
    with contextlib.redirect_stdout(log):
        tuned = bf.section_accuracy(ns, numbers, res, printing=False)
        bf.section_factory(ns, sets, numbers, tuned, res)
    rows = []
    for key, title in (("accuracy", "ESE650 sets 1–6, datasheet calibration + rest biases"),
                       ("factory", "ESE650 sets 1–6, factory calibration (leave-one-out)")):
        sec = res.get(key, {})
        if "rows" not in sec:
            continue
        by_label = {r["filter"]: r for r in sec["rows"]}
        vals = {OURS: by_label[bf.OURS_LABEL]["mean_tilt"]}
        for k in PEER_KEYS:
            if k in _PEERS:
                lab = _PEERS[k].label + (" (tuned)" if _PEERS[k].tuned else "")
                vals[k] = by_label[lab]["mean_tilt"]
        totals = {OURS: by_label[bf.OURS_LABEL]["mean_total"],
                  "tilt_body": by_label[bf.OURS_LABEL]["mean_tilt_body"]}
        rows.append((title, vals, totals))
    wall = time.perf_counter() - t0
    cpu = _cpu() - c0
    lines = ["#### ESE650 sets 1–6 (as `bench_filter.py` scores them)", "",
             md_table(["calibration", "ours (`ese650` profile)", "ours, the mounting removed"]
                      + [_PEERS[k].label for k in PEER_KEYS if k in _PEERS],
                      [[t] + [_fmt(v[OURS]), _fmt(tt["tilt_body"])]
                       + [_fmt(v[k]) for k in PEER_KEYS if k in v] for t, v, tt in rows]),
             "", "Tilt (inclination) RMS in degrees, initial heading removed, mean over sets "
             "1–6; the peers at the grid point with the best mean total on these sets "
             "(bench_filter's choice; the factory rows keep the datasheet rows' points); "
             "*the mounting removed*: after one constant body-side rotation fitted on the "
             "gravity directions (`evaluation.tilt_mounting`: the IMU's axes against the "
             "Vicon markers')"
             + (", quick grids" if args.quick else "") + f". _{ESE650_SOURCE}._", "",
             f"_{wall:.0f} s wall, {cpu:.0f} s CPU._"]
    text = "\n".join(lines)
    print(text + "\n")
    out["ese650"] = {"rows": [{"calibration": t, "mean_tilt": v, "mean_total": tt}
                              for t, v, tt in rows],  # tt: ours' total and tilt_body "bench_filter": res,
                     "bench_filter_log": log.getvalue(), "wall_s": wall, "cpu_s": cpu,
                     "text": text}
    return rows


# ---- simulator -------------------------------------------------------------------------------
def section_sim(args, out: dict) -> list:
    import bench_sim as bs
    from ukf_orientation.core.filter.profiles import profile_params

    overrides = json.loads(args.params) if args.params else {}
    bs._ours = lambda profile: (FilterParams(**overrides) if profile is None
                                else profile_params(profile))
    bs.PEERS.clear()
    bs.PEERS.update({k: _PEERS[k] for k in PEER_KEYS if k in _PEERS})
    ns = argparse.Namespace(quick=True, jobs=args.jobs, seeds=[4], duration=20.0)
    t0 = time.perf_counter()
    c0 = _cpu()
    keys = bs.make_runs(bs.MODELS, ns.seeds, ns.duration)
    r0 = bs._RECS[keys[0]]
    estimate(r0.ts[:5], r0.accel[:5], r0.gyro[:5])
    res: dict = {}
    log = io.StringIO()
    with contextlib.redirect_stdout(log):
        bs.section_accuracy(ns, keys, res)
    acc = res["accuracy"]
    rows = []
    for model in bs.MODELS:
        for who in ["ours"] + (["ours_profile"] if model == "ese650" else []):
            vals = {OURS: acc["models"][f"{model}:{who}"]["mean"]}
            for k in PEER_KEYS:
                if f"{k}:{model}" in acc["peers_best"]:
                    vals[k] = acc["peers_best"][f"{k}:{model}"]["mean"]
            rates = ", ".join(f"{r:g}" for r in bs.MODELS[model])
            title = (f"simulator, {model} ({rates} Hz)"
                     + (", ours with the `ese650` profile" if who == "ours_profile" else ""))
            rows.append((title, vals))
    wall = time.perf_counter() - t0
    cpu = _cpu() - c0
    out["sim"] = {"rows": [{"data": t, "mean": v} for t, v in rows], "bench_sim": res,
                  "bench_sim_log": log.getvalue(), "wall_s": wall, "cpu_s": cpu,
                  "jobs": args.jobs}
    print(f"_Simulator summary (bench_sim quick path, seed 4, 20 s runs): {wall:.0f} s wall, "
          f"{cpu:.0f} s CPU, {args.jobs} worker(s)._\n")
    return rows


# ---- the summary -----------------------------------------------------------------------------
def summary_table(broad_sum, ese_rows, sim_rows) -> str:
    keys = [k for k in PEER_KEYS if k in _PEERS]
    header = ["data", "metric", "ours"] + [_PEERS[k].label for k in keys] + ["ours / VQF"]
    rows = []

    def add(title, metric, vals):
        present = [vals.get(OURS)] + [vals.get(k) for k in keys]
        finite = [v for v in present if v is not None and math.isfinite(v)]
        lo = min(finite) if finite else None
        cells = [("—" if v is None else f"**{_fmt(v)}**" if v == lo else _fmt(v))
                 for v in present]
        ratio = (vals[OURS] / vals["vqf"]) if vals.get("vqf") else None
        rows.append([title, metric] + cells + [_fmt(ratio)])

    if broad_sum:
        add("BROAD, 12 real trials (mean)", "inclination RMSE over `movement`", broad_sum)
    for title, vals, _ in ese_rows or []:
        add(title, "tilt RMS, heading aligned", vals)
    for title, vals in sim_rows or []:
        add(title, "inclination RMSE, 7 motions", vals)
    return md_table(header, rows, "ll" + "r" * (len(keys) + 2))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sections", default=",".join(SECTIONS),
                    help=f"comma-separated subset of {','.join(SECTIONS)}")
    ap.add_argument("--broad", default=str(REPO.parent / "shared" / "data" / "broad"),
                    help="folder of the BROAD NN_name.npz trials (default ../shared/data/broad)")
    ap.add_argument("--data-root", default=str(REPO.parent / "shared" / "data" / "ese650"),
                    help="ESE650 data root (default ../shared/data/ese650)")
    ap.add_argument("--params", metavar="JSON",
                    help="FilterParams overrides for ours (BROAD and simulator rows), e.g. "
                         "'{\"velocity_std\": 0.5}'")
    ap.add_argument("--quick", action="store_true",
                    help="the peers' reduced grids, no widening (not for publication)")
    ap.add_argument("--widen", type=int, default=3,
                    help="rounds of widening a peer's grid where its best point is on an edge")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--cache", default=str(REPO / "out" / "bench_real_cache.json"),
                    help="JSON cache of BROAD runs ('' for none)")
    ap.add_argument("--json", metavar="FILE", default=str(REPO / "out" / "bench_real.json"),
                    help="where to write every figure as JSON (default out/bench_real.json)")
    ap.add_argument("--write-docs", metavar="PATH",
                    help=f"write the tables between {BEGIN} and its END marker into PATH")
    args = ap.parse_args(argv)
    sections = [s.strip() for s in args.sections.split(",") if s.strip()]
    bad = [s for s in sections if s not in SECTIONS]
    if bad:
        ap.error(f"unknown section(s) {', '.join(bad)}; choose from {', '.join(SECTIONS)}")
    if args.params:
        try:
            FilterParams(**json.loads(args.params))
        except Exception as exc:  # noqa: BLE001 - say what is wrong with the argument
            ap.error(f"--params: {exc}")

    t0 = time.perf_counter()
    _PEERS.update({p.key: p for p in peerlib.available_peers() if p.key in PEER_KEYS})
    missing = [k for k in PEER_KEYS if k not in _PEERS]
    out: dict = {"sections": sections, "quick": args.quick, "params": args.params,
                 "peers": {k: {"label": p.label, "defaults": p.defaults, "note": p.note}
                           for k, p in _PEERS.items()}, "cpu_s": {}}
    print("# ukf_orientation real-data benchmark\n")
    print(f"_{time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} CPUs, sections "
          f"{', '.join(sections)}{'; --quick' if args.quick else ''}"
          + (f"; peers not installed: {', '.join(missing)}" if missing else "") + "._\n")
    broad_sum = ese_rows = sim_rows = None
    timing = {}
    for name, fn in (("broad", section_broad), ("ese650", section_ese650),
                     ("sim", section_sim)):
        if name in sections:
            ts, cs = time.perf_counter(), _cpu()
            r = fn(args, out)
            timing[name] = {"wall_s": time.perf_counter() - ts, "cpu_s": _cpu() - cs}
            if name == "broad":
                broad_sum = r
            elif name == "ese650":
                ese_rows = r
            else:
                sim_rows = r
    out["timing"] = timing
    summary = summary_table(broad_sum, ese_rows, sim_rows)
    sources = [BROAD_SOURCE] if broad_sum else []
    sources += [ESE650_SOURCE] if ese_rows else []
    head = "\n".join([
        "Inclination error in degrees (the angle between the true and the estimated "
        "vertical), lower is better, the best of each row in bold; ours at the generic "
        "defaults on BROAD and the simulator, with the `ese650` profile on the ESE650 sets; "
        "every peer at its best grid point on the very data of its row.", "",
        summary, "",
        *(f"_{s}._" for s in sources)])
    print("## Real data first: the summary\n")
    print(head + "\n")
    doc = head
    for name in ("broad", "ese650"):
        if isinstance(out.get(name), dict) and "text" in out[name]:
            doc += "\n\n" + out[name]["text"]
    out["summary_markdown"] = head
    out["total_s"] = time.perf_counter() - t0
    print(f"_Total {out['total_s']:.0f} s wall; per section: "
          + ", ".join(f"{k} {v['wall_s']:.0f} s wall / {v['cpu_s']:.0f} s CPU"
                      for k, v in timing.items()) + "._")
    if args.write_docs:
        write_docs(args.write_docs, doc)
        print(f"\n(tables written to {args.write_docs} between {BEGIN} and {END})")
    if args.json:
        write_json(args.json, out)
        print(f"(JSON written to {args.json})")
    return 0




if __name__ == "__main__":
    sys.exit(main())
