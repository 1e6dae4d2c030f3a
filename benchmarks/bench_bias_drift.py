#!/usr/bin/env python3
"""A gyro bias that changes after the start: ours against VQF on the simulator.

The simulator's sensor models keep their biases nearly constant (a slow random walk), as
the real recordings in shared/ do (a few minutes of a warmed-up sensor). A MEMS gyro
that warms up, or whose surroundings change temperature, does not: its bias moves by
0.1–1 °/s over minutes. Here each run's gyro gets
:func:`~ukf_orientation.core.sim.sensors.gyro_bias_drift` added (from 30 s, along a body
axis that is mostly vertical for a level body, linearly over 60 s, or as a step), and the
error is scored from 30 s to the end (90 s runs, the motion classes ``slow``, ``rests``,
``drive`` and ``translation``, seeds 1–2):

6d
    inclination RMSE and its maximum (degrees): ours at the defaults and at ``--compare``
    (default: the previous default ``gyro_bias_walk`` 2e-5), VQF 6D at its library
    defaults;
9d
    the same runs with a clean magnetometer (48 µT, 60° dip, 0.6 µT noise per sample):
    heading RMSE and its maximum, ours against VQF 9D at its library defaults.

Scenarios: the consumer model (100 Hz) with a ramp of 1 °/s and a step of 2 °/s, the
calibrated model (286 Hz) with a ramp of 0.3 °/s, and both with no drift (what the
larger bias walk costs where the bias holds still). Nothing here asserts anything.

    .venv/bin/python benchmarks/bench_bias_drift.py [--sections 6d,9d]
        [--compare '{"gyro_bias_walk": 2e-5}'] [--json out/bench_bias_drift.json]
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

import peers as peerlib  # noqa: E402

from ukf_orientation.core.data.evaluation import broad_errors  # noqa: E402
from ukf_orientation.core.filter.params import FilterParams  # noqa: E402
from ukf_orientation.core.filter.ukf import estimate  # noqa: E402
from ukf_orientation.core.sim.magnetometer import MagSpec, sample_mag  # noqa: E402
from ukf_orientation.core.sim.motions import motion  # noqa: E402
from ukf_orientation.core.sim.sensors import gyro_bias_drift, sample_imu, sensor  # noqa: E402

SECTIONS = ("6d", "9d")
MOTIONS = ("slow", "rests", "drive", "translation")
SEEDS = (1, 2)
DURATION = 90.0
START = 30.0
#: (label, sensor model, rate Hz, change °/s, ramp s)
SCENARIOS = (
    ("consumer, no drift", "consumer", 100.0, 0.0, 60.0),
    ("consumer, ramp 1 °/s in 60 s", "consumer", 100.0, 1.0, 60.0),
    ("consumer, step 2 °/s", "consumer", 100.0, 2.0, 0.0),
    ("calibrated, no drift", "calibrated", 286.0, 0.0, 60.0),
    ("calibrated, ramp 0.3 °/s in 60 s", "calibrated", 286.0, 0.3, 60.0),
)


def _runs(model: str, rate: float, change: float, ramp: float):
    for name in MOTIONS:
        for seed in SEEDS:
            rec = sample_imu(motion(name, DURATION, seed=seed, rest=3.0),
                             sensor(model, rate), seed=seed)
            gyro = rec.gyro + gyro_bias_drift(rec.ts, change, start=START, ramp=ramp)
            dt = float(np.median(np.diff(rec.ts)))
            mag = sample_mag(rec.ts, rec.orientation,
                             MagSpec(field_norm=48e-6, dip_deg=60.0,
                                     noise_density=0.6e-6 * math.sqrt(dt)), seed=seed).mag
            yield rec, gyro, mag


def _score(q, truth, mask, which: int) -> tuple[float, float]:
    e = np.degrees(broad_errors(q, truth)[which][mask])
    return float(np.sqrt(np.mean(e * e))), float(e.max())


def run(sections, ours: dict, compare: dict) -> list[dict]:
    rows = []
    for label, model, rate, change, ramp in SCENARIOS:
        acc: dict[str, list] = {}
        for rec, gyro, mag in _runs(model, rate, change, ramp):
            after = rec.ts >= START
            q0 = peerlib.initial_attitude_9d(rec.accel[0], mag[0])
            res = {}
            if "6d" in sections:
                for who, kw in (("ours", ours), ("compare", compare)):
                    q = estimate(rec.ts, rec.accel, gyro, params=FilterParams(**kw))
                    res[f"6d {who}"] = _score(q, rec.orientation, after, 0)
                qv = peerlib.run_vqf(rec.ts, rec.accel, gyro, q0)
                res["6d vqf"] = _score(qv, rec.orientation, after, 0)
            if "9d" in sections:
                for who, kw in (("ours", ours), ("compare", compare)):
                    q = estimate(rec.ts, rec.accel, gyro, params=FilterParams(**kw), mag=mag)
                    res[f"9d {who}"] = _score(q, rec.orientation, after, 1)
                qv = peerlib.run_vqf9(rec.ts, rec.accel, gyro, mag, q0)
                res["9d vqf"] = _score(qv, rec.orientation, after, 1)
            for k, v in res.items():
                acc.setdefault(k, []).append(v)
        row = {"scenario": label}
        for k, v in acc.items():
            a = np.asarray(v)
            row[k] = {"rms": float(np.sqrt(np.mean(a[:, 0] ** 2))), "max": float(a[:, 1].max())}
        rows.append(row)
        print(f"  {label}: " + ", ".join(f"{k} {d['rms']:.2f}/{d['max']:.1f}"
                                         for k, d in row.items() if k != "scenario"),
              file=sys.stderr, flush=True)
    return rows


def table(rows, prefix: str, what: str, compare_name: str) -> str:
    out = [f"| scenario | ours (defaults) | ours ({compare_name}) | VQF (library defaults) |",
           "|---|---:|---:|---:|"]
    for r in rows:
        if f"{prefix} ours" not in r:
            continue
        cell = lambda k: f"{r[k]['rms']:.2f} / {r[k]['max']:.1f}"  # noqa: E731
        out.append(f"| {r['scenario']} | **{cell(prefix + ' ours')}** | "
                   f"{cell(prefix + ' compare')} | {cell(prefix + ' vqf')} |")
    return f"{what}, RMS / max over 30–90 s, degrees:\n\n" + "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections", default=",".join(SECTIONS))
    ap.add_argument("--params", default="{}", help="JSON overrides of FilterParams for ours")
    ap.add_argument("--compare", default='{"gyro_bias_walk": 2e-5}',
                    help="JSON overrides for the second column (default: the previous "
                         "default bias walk)")
    ap.add_argument("--json", type=Path, default=REPO / "out" / "bench_bias_drift.json")
    args = ap.parse_args(argv)
    sections = [s.strip() for s in args.sections.split(",") if s.strip()]
    bad = [s for s in sections if s not in SECTIONS]
    if bad:
        ap.error(f"unknown section(s) {', '.join(bad)}; choose from {', '.join(SECTIONS)}")
    try:
        ours, compare = json.loads(args.params), json.loads(args.compare)
        FilterParams(**ours), FilterParams(**compare)
    except (ValueError, TypeError) as exc:
        ap.error(f"--params / --compare: {exc}")
    rows = run(sections, ours, compare)
    name = ", ".join(f"{k} {v:g}" for k, v in compare.items()) or "defaults"
    if "6d" in sections:
        print(table(rows, "6d", "Inclination, 6-axis", name) + "\n")
    if "9d" in sections:
        print(table(rows, "9d", "Heading, with the magnetometer", name) + "\n")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"params": ours, "compare": compare, "rows": rows},
                                    indent=1))
    print(f"(figures also in {args.json})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
