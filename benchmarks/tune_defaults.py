#!/usr/bin/env python3
"""How the generic defaults (``PARAMETER_SPECS``) were chosen: a coordinate search on the
simulator, seeds 1–3 (the benchmarks score seeds 4–6).

Models: consumer MEMS at 100 Hz, the calibrated industrial unit at 286 Hz, the tactical
unit at 1 kHz (the rates are interchangeable: the tuning is continuous-time). Objective,
lower is better: the worst model's mean inclination RMSE relative to VQF at its best
``tauAcc`` for that model, + 0.1 × the mean of those ratios, + a penalty when a single run
is above 1.8× VQF, + a penalty when the gyro-scale state costs more than 4 % on the
consumer and calibrated models with their scale error set to zero.

    .venv/bin/python benchmarks/tune_defaults.py [--rounds 2]

Prints the best parameter set (the defaults are then written into core/filter/params.py by
hand, and config/ukf.yaml by benchmarks/write_defaults.py). About 5 minutes a round.
"""
from __future__ import annotations

import argparse
import json
from dataclasses import replace

import numpy as np

from _tuning import SimSet, coordinate_search

from ukf_orientation.core.sim.sensors import sensor
from ukf_orientation.core.filter.params import FilterParams

GRID = {
    "velocity_decay_time": [1.0, 2.0, 3.0, 5.0],
    "velocity_time": [0.3, 0.5, 1.0],
    "velocity_std": [0.15, 0.2, 0.3, 0.45],
    "gyro_scale_std": [0.007, 0.01, 0.015],
    "gyro_noise_density": [2e-4, 5e-4, 1e-3],
    "accel_noise_density": [5e-3, 1e-2, 2e-2],
    "initial_accel_bias_std": [0.03, 0.05, 0.1, 0.2],
    "accel_bias_walk": [1e-5, 1e-4, 1e-3],
    "initial_gyro_bias_std": [0.01, 0.02, 0.03],
    "gyro_bias_walk": [2e-5, 1e-4, 3e-4],
    "lever_arm": [0.05, 0.1, 0.2],
    "rest_velocity_std": [0.0003, 0.001, 0.003],
    "rest_min_time": [1.0, 1.5, 2.0],
    "rest_gyro_threshold": [0.002, 0.005, 0.01],
    "rest_accel_threshold": [0.2, 0.5, 1.0],
}
SEEDS = (1, 2, 3)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    sets = [SimSet("consumer", 100.0, SEEDS), SimSet("calibrated", 286.0, SEEDS),
            SimSet("tactical", 1000.0, SEEDS)]
    no_scale = [SimSet(m, r, SEEDS[:2], spec=replace(sensor(m, r), gyro_scale_std=0.0,
                                                     gyro_scale_offset=(0.0, 0.0, 0.0)))
                for m, r in (("consumer", 100.0), ("calibrated", 286.0))]

    def objective(kw):
        p = FilterParams(**kw)
        ratios, worst = [], 0.0
        for s in sets:
            o = s.ours(p)
            ratios.append(o.mean() / s.vqf.mean())
            worst = max(worst, float((o / s.vqf).max()))
        off = replace(p, gyro_scale_std=1e-8, gyro_scale_walk=0.0)
        cost = [s.ours(p).mean() / s.ours(off).mean() - 1.0 for s in no_scale]
        return (max(ratios) + 0.1 * np.mean(ratios) + 0.2 * max(0.0, worst - 1.8)
                + sum(3.0 * max(0.0, c - 0.04) for c in cost), ratios, worst, cost)

    start = {k: v for k, v in FilterParams().as_dict().items() if k in GRID}
    best = coordinate_search(start, GRID, objective, args.rounds)
    o, ratios, worst, cost = objective(best)
    print(json.dumps(best, indent=1))
    print("ratio to VQF per model:", dict(zip((s.name for s in sets), np.round(ratios, 3))),
          f"worst run {worst:.2f}; scale-state cost on scale-free sensors",
          [f"{100 * c:+.1f} %" for c in cost])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
