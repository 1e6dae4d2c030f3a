#!/usr/bin/env python3
"""What each part of the filter does: every variant switches one part off (or back to how
the previous filter did it), scored on real BROAD trials, the simulator and the real
ESE650 sets.

* BROAD (``../shared/data/broad``, skipped with a note where absent): the twelve trials of
  a real calibrated IMU; our mean inclination RMSE over ``movement`` as a multiple of
  VQF's (library defaults, its best grid point there) in the same run.
* Simulator: every sensor model at its usual rate, every motion class, seeds 4 and 5
  (not used for tuning), 40 s; mean inclination RMSE relative to VQF at its best
  ``tauAcc`` per model (the generic models at the defaults, the ESE650-like board with the
  ``ese650`` profile — each variant changes that base).
* Real sets 1–6, datasheet calibration + rest biases, the ``ese650`` profile: mean RMS
  total / tilt, degrees, initial heading removed.

The first rows are the filter of commit ``b74fbbd`` (the one before issue 9's design: ω in
the state, gyro as a measurement) and of ``698807b`` (issue 9's design before issue 18 made
real IMUs the judge), each run from a ``git archive`` of that commit at its own defaults.
Prints a markdown table.

    .venv/bin/python benchmarks/ablate.py [--data-root ../shared/data/ese650] [--quick]
"""
from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from _tuning import SimSet
from baseline import Baseline

import peers as peerlib

from ukf_orientation.core.data.broad import BroadError, load_trials
from ukf_orientation.core.data.calibration import Calibration
from ukf_orientation.core.data.datasets import find_sets
from ukf_orientation.core.data.evaluation import broad_metrics, evaluate
from ukf_orientation.core.filter.profiles import profile_params
from ukf_orientation.core.filter.ukf import estimate
from ukf_orientation.core.filter.params import FilterParams

REPO = Path(__file__).resolve().parents[1]
BASELINES = ("b74fbbd", "698807b")
MODELS = (("consumer", 100.0), ("calibrated", 286.0), ("tactical", 1000.0), ("ese650", 100.0))
#: label, changes to the base parameters, frozen gyro flagged (real sets)
VARIANTS = [
    ("**this filter**", {}, True),
    ("no rate-proportional attitude noise (`gyro_rate_noise` 0)", {"gyro_rate_noise": 0.0},
     True),
    ("a fixed velocity spread (`velocity_adapt_time` 0)", {"velocity_adapt_time": 0.0}, True),
    ("the gyro scale walking (`gyro_scale_walk` 10⁻⁵/√s, issue 9's)",
     {"gyro_scale_walk": 1e-5}, True),
    ("issue 9's priors (`initial_accel_bias_std` 0.1, `gyro_scale_std` 0.01)",
     {"initial_accel_bias_std": 0.1, "gyro_scale_std": 0.01}, True),
    ("issue 9's velocity model (`velocity_std` 0.3, `velocity_decay_time` 2, "
     "`rest_velocity_std` 0.001)",
     {"velocity_std": 0.3, "velocity_decay_time": 2.0, "rest_velocity_std": 0.001}, True),
    ("no velocity forgetting (`velocity_decay_time` 10⁶ s)", {"velocity_decay_time": 1e6}, True),
    ("lever-arm widening on (`lever_arm` 0.1 m)", {"lever_arm": 0.1}, True),
    ("no rest detection (`rest_min_time` 0)", {"rest_min_time": 0.0}, True),
    ("no gyro-scale state", {"gyro_scale_std": 1e-8, "gyro_scale_walk": 0.0,
                             "max_gyro_scale_error": 1e-6}, True),
    ("no accelerometer-bias state", {"initial_accel_bias_std": 1e-8, "accel_bias_walk": 0.0,
                                     "max_accel_bias": 1e-6}, True),
    ("accelerometer as a point sample (`accel_timing` 1)", {"accel_timing": 1.0}, True),
    ("accelerometer as an interval mean (`accel_timing` 0.5)", {"accel_timing": 0.5}, True),
    ("direct gravity update on (`gravity_direction_noise` 0.05)",
     {"gravity_direction_noise": 0.05}, True),
    ("direct gravity update off", {"gravity_direction_noise": 0.0}, True),
    ("no heading cap (`max_heading_std` 1.5 rad)", {"max_heading_std": 1.5}, True),
    ("frozen gyro used as if valid", {}, False),
]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data-root", type=Path, default=REPO.parent / "shared/data/ese650")
    ap.add_argument("--broad", type=Path, default=REPO.parent / "shared/data/broad")
    ap.add_argument("--quick", action="store_true", help="one seed, 20 s runs")
    args = ap.parse_args()
    seeds, duration = ((4,), 20.0) if args.quick else ((4, 5), 40.0)
    sims = {m: SimSet(m, r, seeds, duration) for m, r in MODELS}
    real = []
    for s in find_sets(args.data_root, with_vicon=True):
        imu, vic = s.imu(), s.vicon()
        a, g, frozen = Calibration.from_rest(imu.counts, imu.ts).apply(imu.counts)
        real.append((imu.ts, a, g, frozen, vic))

    try:
        trials = load_trials(args.broad)
    except BroadError as exc:
        print(f"(no BROAD column: {exc})")
        trials = []
    vqf_broad = np.array([broad_metrics(peerlib.run_vqf(t.ts, t.accel, t.gyro, None), t.quat,
                                        t.scored).inclination for t in trials])

    def broad_cell(qs) -> str:
        if not trials:
            return "–"
        ours = [broad_metrics(q, t.quat, t.scored).inclination for q, t in zip(qs, trials)]
        return f"{np.sum(ours) / vqf_broad.sum():.2f}"

    def base(model):
        return profile_params("ese650") if model == "ese650" else FilterParams()

    header = (["variant", "BROAD (× VQF)"] + [f"{m} (× VQF)" for m, _ in MODELS]
              + ["ESE650 sets: total / tilt"])
    rows = []
    from _tuning import incl
    for commit in BASELINES:        # the earlier filters, each from its own commit
        old = Baseline(commit)
        try:
            runs = {f"{m}_{i}": (r.ts, r.accel, r.gyro, np.ones(len(r), bool))
                    for m, s in sims.items() for i, r in enumerate(s.runs)}
            runs.update({f"real_{i}": (ts, a, g, ~fr)
                         for i, (ts, a, g, fr, _) in enumerate(real)})
            runs.update({f"broad_{i}": (t.ts, t.accel, t.gyro, np.ones(len(t), bool))
                         for i, t in enumerate(trials)})
            q = old.estimate_many(runs)
        finally:
            old.close()
        cells = [f"filter of {commit} (its defaults)",
                 broad_cell([q[f"broad_{i}"] for i in range(len(trials))])]
        for m, _ in MODELS:
            o = np.array([incl(q[f"{m}_{i}"], r.orientation)
                          for i, r in enumerate(sims[m].runs)])
            cells.append(f"{o.mean() / sims[m].vqf.mean():.2f}")
        met = [evaluate(ts, q[f"real_{i}"], vic.ts, vic.quats)[0]
               for i, (ts, _, _, _, vic) in enumerate(real)]
        cells.append(f"{np.mean([x.total for x in met]):.2f} / "
                     f"{np.mean([x.tilt for x in met]):.2f}")
        rows.append(cells)
        print("  " + " | ".join(cells), flush=True)
    for label, change, flag in VARIANTS:
        p0 = replace(FilterParams(), **change)
        cells = [label, broad_cell([estimate(t.ts, t.accel, t.gyro, None, p0) for t in trials])
                 if flag else "–"]
        for m, _ in MODELS:
            s = sims[m]
            cells.append(f"{s.ours(replace(base(m), **change)).mean() / s.vqf.mean():.2f}")
        p = replace(profile_params("ese650"), **change)
        met = []
        for ts, a, g, frozen, vic in real:
            valid = ~frozen if flag else np.ones(len(ts), bool)
            met.append(evaluate(ts, estimate(ts, a, g, valid, p), vic.ts, vic.quats)[0])
        cells.append(f"{np.mean([x.total for x in met]):.2f} / {np.mean([x.tilt for x in met]):.2f}")
        rows.append(cells)
        print("  " + " | ".join(cells), flush=True)
    print("\n| " + " | ".join(header) + " |\n|" + "|".join(["---"] * len(header)) + "|")
    for r in rows:
        print("| " + " | ".join(r) + " |")
    print(f"\n_Simulator: seeds {', '.join(map(str, seeds))}, {duration:g} s runs; VQF at its "
          f"best tauAcc per model ({', '.join(f'{m} {s.tau:g}' for m, s in sims.items())})._")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
