#!/usr/bin/env python3
"""What the lever-arm widening (``lever_arm``) does when the IMU sits far from the centre
of rotation: the simulated consumer (100 Hz) and calibrated (286 Hz) models with the IMU
0.03 m (the models' own) and 0.3 m from the centre, every motion class, seeds 4 and 5
(not used for tuning), 40 s; mean inclination RMSE relative to VQF at its best ``tauAcc``.
Columns: the default (``lever_arm`` 0: no widening), a widening of 0.1 m, and the true
lever arm.

    .venv/bin/python benchmarks/lever_arm.py
"""
from __future__ import annotations

from dataclasses import replace

from _tuning import SimSet

from ukf_orientation.core.filter.params import FilterParams
from ukf_orientation.core.sim.sensors import sensor

MODELS = (("consumer", 100.0), ("calibrated", 286.0))


def main() -> int:
    print("| IMU from the centre | model | default (`lever_arm` 0) | `lever_arm` 0.1 m | "
          "`lever_arm` = true |")
    print("|---|---|---|---|---|")
    for lever in (0.03, 0.3):
        for model, rate in MODELS:
            spec = replace(sensor(model, rate), lever_arm=(lever, 0.0, 0.6 * lever))
            s = SimSet(model, rate, (4, 5), 40.0, spec=spec)
            cells = [s.ours(replace(FilterParams(), **kw)).mean() / s.vqf.mean()
                     for kw in ({}, {"lever_arm": 0.1}, {"lever_arm": lever})]
            print(f"| {lever:g} m | {model} | " + " | ".join(f"{c:.2f}×" for c in cells) + " |",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
