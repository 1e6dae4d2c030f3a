#!/usr/bin/env python3
"""Ablations of the filter's extensions beyond Kraft on ESE650 sets 1–6 (datasheet
calibration + rest biases): mean RMS total / tilt in degrees. Prints a markdown table.

    .venv/bin/python benchmarks/ablate.py [--data-root ../shared/data/ese650]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ukf_orientation.core.calibration import Calibration
from ukf_orientation.core.datasets import find_sets
from ukf_orientation.core.evaluation import evaluate
from ukf_orientation.core.ukf import estimate
from ukf_orientation.core.ukf_params import FilterParams

VARIANTS = [
    ("**defaults**", {}, True),
    ("no gyro scale state", dict(scale_noise=0.0, initial_scale_std=1e-8), True),
    ("no gyro bias and no scale state",
     dict(scale_noise=0.0, initial_scale_std=1e-8, bias_noise=0.0, initial_bias_std=1e-8), True),
    ("no heading-variance cap (`max_heading_std` = 3.2 rad)", dict(max_heading_std=3.2), True),
    ("frozen gyro used as if valid", {}, False),
    ("no adaptive accelerometer trust",
     dict(accel_norm_tolerance=10.0, accel_rate_tolerance=1000.0), True),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-root", type=Path,
                    default=Path(__file__).resolve().parents[1].parent / "shared/data/ese650")
    args = ap.parse_args()
    data = []
    for s in find_sets(args.data_root, with_vicon=True):
        imu, vic = s.imu(), s.vicon()
        a, g, frozen = Calibration.from_rest(imu.counts, imu.ts).apply(imu.counts)
        data.append((imu.ts, a, g, frozen, vic))
    print("| variant | mean total / tilt | total per set |\n|---|---|---|")
    for name, kw, handle_freeze in VARIANTS:
        p = FilterParams(**kw)
        r = []
        for ts, a, g, frozen, vic in data:
            valid = ~frozen if handle_freeze else np.ones(len(ts), bool)
            m, _ = evaluate(ts, estimate(ts, a, g, valid, p), vic.ts, vic.quats)
            r.append((m.total, m.tilt))
        r = np.array(r)
        per = ", ".join(f"{v:.1f}" for v in r[:, 0])
        print(f"| {name} | {r[:, 0].mean():.2f} / {r[:, 1].mean():.2f} | {per} |")


if __name__ == "__main__":
    main()
