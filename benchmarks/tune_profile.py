#!/usr/bin/env python3
"""How ``config/ese650.yaml`` was chosen: a coordinate search over the filter parameters on
the real ESE650 sets 1–6 — datasheet calibration with rest biases, and leave-one-out
factory calibrations — together with the simulated ESE650-like board (seeds 1–3), so that
no setting fits the six recordings alone.

Objective, lower is better: datasheet mean total + 2 × tilt, + factory mean total + 2 × tilt
(degrees), + 5 × how far the simulated board's mean inclination RMSE rises above 0.75× VQF's
(best ``tauAcc``), + 2 × how far its worst run rises above 1.9× VQF's.

Only physical values are searched: the gyro-scale error does not walk (``gyro_scale_walk``
0: a board's sensitivity does not drift by percents a minute; the prior 5–8 % covers the
datasheet's error), the other densities and time constants within what the board's
datasheet and the rig's motion allow.

``--leave-one-out`` is how the profile is judged: for each set N, the search runs on the
other five sets only (the factory calibration of each set is already fitted without it),
and set N is scored with the result; the held-out figures are what docs/filter.md reports
next to the in-sample ones.

    .venv/bin/python benchmarks/tune_profile.py [--data-root ../shared/data/ese650]
        [--rounds 2] [--leave-one-out] [--write]

``--write`` writes the in-sample result to config/ese650.yaml (every filter parameter, so
that the generic defaults can change without moving the profile; the player's covariances
and the board's calibration, ``calibration_file: ese650_calibration.yaml`` in the player's
and the ukf node's sections, as :func:`profile_text` writes them). A few minutes a round;
``--leave-one-out`` six times that.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from _tuning import SimSet, coordinate_search

from ukf_orientation.conversions.replay import ACCEL_VAR, GYRO_VAR
from ukf_orientation.core.data import calibration_fit as cf
from ukf_orientation.core.data.calibration import Calibration
from ukf_orientation.core.data.datasets import find_sets
from ukf_orientation.core.data.evaluation import evaluate
from ukf_orientation.core.filter.profiles import (MAT_CALIBRATION, load_profile,
                                                  parameters_file_text)
from ukf_orientation.core.filter.ukf import estimate, params_for
from ukf_orientation.core.filter.params import PARAMETER_SPECS, FilterParams

REPO = Path(__file__).resolve().parents[1]
GRID = {
    "gyro_rate_noise": [0.0, 0.001, 0.003, 0.01],
    "gravity_direction_noise": [0.03, 0.05, 0.08],
    "accel_norm_tolerance": [0.2, 0.4],
    "max_heading_std": [0.07, 0.1, 0.15],
    "gyro_noise_density": [3e-4, 5e-4, 1e-3],
    "gyro_scale_std": [0.05, 0.08],
    "velocity_std": [0.2, 0.3, 0.5],
    "velocity_decay_time": [1.0, 2.0, 5.0],
    "velocity_adapt_time": [0.0, 5.0],
    "accel_timing": [0.5, 1.0],
    "initial_accel_bias_std": [0.02, 0.05, 0.1],
    "missing_gyro_noise": [1.0, 2.0],
    "rest_velocity_std": [0.003, 0.01],
}
#: Held at these values: physical, not tuned. camera_map_tilt_floor: the board's
#: accelerometer is calibrated level at rest while the board rests tilted by about 0.8°
#: (the recordings' Vicon at rest; the simulator's rest_tilt_deg), and its datasheet
#: scales are 1–2.4 % off: its up is off by about that much, whatever the average.
FIXED = {"gyro_scale_walk": 0.0, "camera_map_tilt_floor": 0.012}
HEADER = """Sensor profile of the ESE650 rig (10-bit IMU at ~100 Hz, datasheet sensitivities off by
−8 / −5 / +3.5 % on the gyro axes, the gyro freezing now and then). A ROS 2 parameters file
and nothing more: the ukf node takes it with --params-file, the launch file and
`ukf-orientation run` pass it to the nodes, and every command that reads ESE650 .mat
recordings (estimate, evaluate, stitch, run) applies it unless --profile says otherwise;
convert takes its calibration. calibration_file names the board's calibration,
config/ese650_calibration.yaml (fitted on the public sets 1–6 by `make
board-calibration`): the player calibrates the raw counts with it (the gyro bias
re-measured at rest, rest_bias gyro), the ukf node takes its gyro_scale_std;
`--calibration datasheet` (calibration_file: datasheet) runs without it.
Written by benchmarks/tune_profile.py (real sets 1–6 and the simulated ESE650-like board);
it lists every filter parameter, so the generic defaults can change without moving it.
See docs/filter.md."""
CALIBRATION_COMMENT = "config/ese650_calibration.yaml, the board's"


def profile_text(best: dict) -> str:
    """The text of config/ese650.yaml for the filter parameters ``best``: the player's
    section (the board's calibration, the per-sample covariances) and the ukf node's
    (``best``, the board's calibration), with :data:`HEADER` and each parameter's unit."""
    comments = {k: PARAMETER_SPECS[k][3] for k in best}
    comments["calibration_file"] = CALIBRATION_COMMENT
    player = {"calibration_file": MAT_CALIBRATION,
              "angular_velocity_covariance": [GYRO_VAR] * 3,
              "linear_acceleration_covariance": [ACCEL_VAR] * 3}
    return parameters_file_text({"player": player,
                                 "ukf": {**best, "calibration_file": MAT_CALIBRATION}},
                                HEADER, comments)


def real_sets(root: Path):
    sets = [(s.number, s.imu(), s.vicon()) for s in find_sets(root, with_vicon=True)]
    ds, fac = [], []
    for i, (n, imu, vic) in enumerate(sets):
        a, g, fr = Calibration.from_rest(imu.counts, imu.ts).apply(imu.counts)
        ds.append((imu.ts, a, g, ~fr, vic, None))
        fitted = cf.fit_calibration([(im, vi) for j, (_, im, vi) in enumerate(sets) if j != i])
        cal = cf.factory_then_rest(fitted, imu.counts, imu.ts)
        a, g, fr = cal.apply(imu.counts)
        fac.append((imu.ts, a, g, ~fr, vic, cal))
    return ds, fac


def score_real(data, p: FilterParams) -> np.ndarray:
    out = []
    for ts, a, g, valid, vic, cal in data:
        pp = p if cal is None else params_for(p, cal)
        m, _ = evaluate(ts, estimate(ts, a, g, valid, pp), vic.ts, vic.quats)
        out.append((m.total, m.tilt))
    return np.array(out)


def _objective(ds, fac, sim, keep):
    """The tuning objective on the sets whose index is in ``keep``."""
    def objective(kw):
        p = FilterParams(**kw)
        d = score_real([ds[i] for i in keep], p)
        f = score_real([fac[i] for i in keep], p)
        o = sim.ours(p)
        ratio, worst = o.mean() / sim.vqf.mean(), float((o / sim.vqf).max())
        return (d[:, 0].mean() + 2 * d[:, 1].mean() + f[:, 0].mean() + 2 * f[:, 1].mean()
                + 5 * max(0.0, ratio - 0.75) + 2 * max(0.0, worst - 1.9), d, f, ratio)
    return objective


def _table(rows) -> str:
    lines = ["| set | in-sample datasheet | held-out datasheet | in-sample factory | "
             "held-out factory |", "|---|---|---|---|---|"]
    for n, a, b, c, d in rows:
        lines.append(f"| {n} | {a[0]:.2f} / {a[1]:.2f} | {b[0]:.2f} / {b[1]:.2f} | "
                     f"{c[0]:.2f} / {c[1]:.2f} | {d[0]:.2f} / {d[1]:.2f} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data-root", type=Path, default=REPO.parent / "shared/data/ese650")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--leave-one-out", action="store_true",
                    help="also tune once per held-out set and score it (nested)")
    ap.add_argument("--write", action="store_true", help="write config/ese650.yaml")
    args = ap.parse_args()
    ds, fac = real_sets(args.data_root)
    numbers = [s.number for s in find_sets(args.data_root, with_vicon=True)]
    sim = SimSet("ese650", 100.0, (1, 2, 3))
    start = FilterParams(**{k: v for k, v in load_profile("ese650").items()
                            if k in PARAMETER_SPECS}).as_dict()
    start.update(FIXED)
    everything = list(range(len(ds)))
    best = coordinate_search(start, GRID, _objective(ds, fac, sim, everything), args.rounds)
    _, d, f, ratio = _objective(ds, fac, sim, everything)(best)
    print(json.dumps(best, indent=1))
    print(f"in-sample: datasheet {d[:, 0].mean():.2f} / {d[:, 1].mean():.2f}, factory "
          f"(leave-one-out calibration) {f[:, 0].mean():.2f} / {f[:, 1].mean():.2f}, "
          f"simulated board {ratio:.2f}× VQF")
    if args.leave_one_out:
        rows, held_d, held_f = [], [], []
        for k in everything:
            keep = [i for i in everything if i != k]
            kw = coordinate_search(start, GRID, _objective(ds, fac, sim, keep), args.rounds,
                                   log=lambda *a: None)
            hd = score_real([ds[k]], FilterParams(**kw))[0]
            hf = score_real([fac[k]], FilterParams(**kw))[0]
            held_d.append(hd)
            held_f.append(hf)
            rows.append((numbers[k], d[k], hd, f[k], hf))
            print(f"set {numbers[k]} held out: datasheet {hd[0]:.2f} / {hd[1]:.2f}, factory "
                  f"{hf[0]:.2f} / {hf[1]:.2f}; {json.dumps(kw)}", flush=True)
        hd, hf = np.mean(held_d, axis=0), np.mean(held_f, axis=0)
        rows.append(("mean", d.mean(axis=0), hd, f.mean(axis=0), hf))
        print(_table(rows))
    if args.write:
        path = REPO / "config" / "ese650.yaml"
        path.write_text(profile_text(best))
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
