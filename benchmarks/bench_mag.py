#!/usr/bin/env python3
"""A quick 9-D figure: ours with the magnetometer against VQF 9D on the BROAD trials.

Metric: BROAD's total orientation error ``2·acos(|e_w|)`` of ``e = q_est ⊗ q_trueᶜ`` (and
its heading and inclination parts), RMS over the ``movement`` samples with known truth,
degrees, **no heading alignment** for either filter. Why none is needed: BROAD's truth
frame is ENU with the horizontal magnetic field along +y (over the first rest of each of
the twelve trials the field seen through the truth lies within 0.2–0.8° of +y, printed
below as "field azimuth"), which is the world frame both filters produce from the field
(ours: magnetic north along +y; VQF: the same ENU convention). Both filters get the same
data: gyro rad/s, accelerometer m/s², magnetometer (ours in tesla, VQF in µT: it only uses
the direction and the relative norm), VQF at the trial's fixed rate.

Development only (``vqf`` is a benchmark extra). Ours at ``FilterParams()`` unless
``--params '{"name": value}'``.

    .venv/bin/python benchmarks/bench_mag.py [--broad DIR] [--params JSON] [--json out.json]

BROAD: D. Laidig, M. Caruso, A. Cereatti, T. Seel, *BROAD — A Benchmark for Robust Inertial
Orientation Estimation*, Data 6(7), 2021, doi:10.3390/data6070072, CC BY 4.0.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

from ukf_orientation.core import quaternion as quat  # noqa: E402
from ukf_orientation.core.data import broad  # noqa: E402
from ukf_orientation.core.data.evaluation import broad_metrics  # noqa: E402
from ukf_orientation.core.filter.params import FilterParams  # noqa: E402
from ukf_orientation.core.filter.ukf import estimate  # noqa: E402

MAGNET_TRIALS = (30, 32, 34, 36)


def field_azimuth_deg(t: broad.BroadTrial) -> float:
    """Azimuth of the horizontal field seen through the truth over the first rest, degrees
    from world +y (positive towards −x, i.e. anticlockwise seen from above)."""
    r = t.first_rest()
    ok = np.isfinite(t.mag[r]).all(axis=1) & t.truth_valid[r]
    mw = quat.rotate(t.quat[r][ok], t.mag[r][ok]).mean(axis=0)
    return math.degrees(math.atan2(-mw[0], mw[1]))


def run_ours(t: broad.BroadTrial, params: FilterParams) -> np.ndarray:
    return estimate(t.ts, t.accel, t.gyro, params=params, mag=t.mag * 1e-6)


def run_vqf9(t: broad.BroadTrial) -> np.ndarray:
    from vqf import VQF

    f = VQF(1.0 / t.fs)
    out = f.updateBatch(np.ascontiguousarray(t.gyro), np.ascontiguousarray(t.accel),
                        np.ascontiguousarray(t.mag))
    return np.asarray(out["quat9D"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--broad", type=Path, default=REPO.parent / "shared" / "data" / "broad")
    ap.add_argument("--params", default="{}", help="JSON overrides of FilterParams")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    params = FilterParams(**json.loads(args.params))
    trials = broad.load_trials(args.broad)
    rows, res = [], {}
    estimate(trials[0].ts[:50], trials[0].accel[:50], trials[0].gyro[:50], params=params,
             mag=trials[0].mag[:50] * 1e-6)                  # compile / load the kernels
    cpu = 0.0
    for t in trials:
        t0 = time.process_time()
        q_ours = run_ours(t, params)
        cpu += time.process_time() - t0
        ours = broad_metrics(q_ours, t.quat, t.movement)
        vqf = broad_metrics(run_vqf9(t), t.quat, t.movement)
        res[t.label] = {"ours": ours.as_dict(), "vqf9d": vqf.as_dict(),
                        "field_azimuth_deg": field_azimuth_deg(t)}
        rows.append((t.number, t.motion_class, ours, vqf, res[t.label]["field_azimuth_deg"]))
        print(f"{t.number:02d} {t.motion_class:28s} ours total {ours.total:5.2f} "
              f"(heading {ours.heading:5.2f}, incl {ours.inclination:4.2f})  VQF 9D total "
              f"{vqf.total:5.2f} (heading {vqf.heading:5.2f}, incl {vqf.inclination:4.2f})  "
              f"ratio {ours.total / vqf.total:4.2f}  field azimuth "
              f"{res[t.label]['field_azimuth_deg']:+.1f}°", flush=True)
    mo = float(np.mean([r[2].total for r in rows]))
    mv = float(np.mean([r[3].total for r in rows]))
    print()
    print("| trial | class | ours total / heading / incl. | VQF 9D total / heading / incl. "
          "| ours / VQF |")
    print("|---|---|---|---|---|")
    for n, cls, o, v, _ in rows:
        print(f"| {n:02d} | {cls} | {o.total:.2f} / {o.heading:.2f} / {o.inclination:.2f} | "
              f"{v.total:.2f} / {v.heading:.2f} / {v.inclination:.2f} | "
              f"{o.total / v.total:.2f} |")
    print(f"| **mean** | | **{mo:.2f}** | **{mv:.2f}** | **{mo / mv:.2f}** |")
    worse = [n for n, _, o, v, _ in rows if n in MAGNET_TRIALS and o.total > v.total]
    print(f"\nmean total: ours {mo:.2f}°, VQF 9D {mv:.2f}° ({mo / mv:.2f}×; target ≤ 0.9×); "
          f"magnet trials worse than VQF 9D: {worse or 'none'}; our CPU {cpu:.1f} s")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"params": json.loads(args.params), "trials": res,
                                         "mean": {"ours": mo, "vqf9d": mv}}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
