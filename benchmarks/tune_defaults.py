#!/usr/bin/env python3
"""How the generic defaults (``PARAMETER_SPECS``) were chosen: real recordings and the
simulator together, judged by a cross-validation that leaves whole BROAD trials out.

Data: the BROAD trials in ``../shared/data/broad`` (a real calibrated IMU against optical
truth; ``--broad DIR``) and the simulator's consumer MEMS at 100 Hz, calibrated industrial
unit at 286 Hz and tactical unit at 1 kHz, all seven motion classes, seeds 1–3, 20 s runs
(the benchmarks score seeds 4–6). Every grid point is run on all of them once; VQF is
scored on the same data (its best ``tauAcc`` per simulated model, its library default on
BROAD, which is also its best grid point there: benchmarks/bench_real.py).

Objective — the issue's targets as margins, larger is better: the smaller of
``0.9 − BROAD ratio`` (our mean inclination RMSE over the trials against VQF's) and
``0.8 − the worst simulated model's ratio``; a grid point is refused when the inclination
NEES/2 of our published covariance averages outside [0.5, 2] on BROAD or a trial is above
2× VQF. Only physically meaningful values are on the grid (a residual rate error of
0.1–0.15 %, scale priors of 1.2–2 %, accelerometer-bias priors of 3–5 mg, velocity
spreads of 0.2–0.3 m/s, the IMU 0–10 cm from the centre of rotation).

Leave-one-trial-out: for each BROAD trial, the grid point that is best on the other eleven
(and the simulator) is scored on the held-out trial; the held-out ratio over the twelve is
the figure docs/filter.md reports beside the in-sample one.

    .venv/bin/python benchmarks/tune_defaults.py [--broad DIR] [--jobs 2] [--grid JSON]

Prints every grid point, the in-sample best and the leave-one-out figures. The defaults
are then written into core/filter/params.py by hand and config/ukf.yaml by
benchmarks/write_defaults.py. About 15 s a grid point on one core.
"""
from __future__ import annotations

import argparse
import itertools
import json
import multiprocessing as mp
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import peers as peerlib  # noqa: E402
from _tuning import SimSet  # noqa: E402

from ukf_orientation.core.data.broad import load_trials  # noqa: E402
from ukf_orientation.core.data.evaluation import broad_metrics, inclination_nees  # noqa: E402
from ukf_orientation.core.filter.params import FilterParams  # noqa: E402
from ukf_orientation.core.filter.ukf import estimate  # noqa: E402

GRID = {
    "gyro_rate_noise": [0.001, 0.0015],
    "gyro_scale_std": [0.012, 0.015, 0.02],
    "initial_accel_bias_std": [0.03, 0.05],
    "velocity_std": [0.2, 0.3],
    "lever_arm": [0.0, 0.05, 0.1],
}
SEEDS = (1, 2, 3)
MODELS = (("consumer", 100.0), ("calibrated", 286.0), ("tactical", 1000.0))

_TRIALS: list = []
_SIMS: list = []


def _broad_scores(trial, params: FilterParams) -> tuple[float, float]:
    """Inclination RMSE over ``movement`` (degrees) and the mean inclination NEES/2."""
    q, cov = estimate(trial.ts, trial.accel, trial.gyro, params=params, covariance=True)
    m = trial.scored
    rmse = broad_metrics(q, trial.quat, m).inclination
    nees = inclination_nees(q[m], cov[m], trial.quat[m])
    return rmse, float(np.nanmean(nees) / 2.0)


def _point(kw: dict) -> dict:
    p = FilterParams(**kw)
    scores = [_broad_scores(t, p) for t in _TRIALS]
    sim = [s.ours(p) for s in _SIMS]
    return {"kw": kw, "broad": [s[0] for s in scores], "nees": [s[1] for s in scores],
            "sim_ratio": [float(o.mean() / s.vqf.mean()) for o, s in zip(sim, _SIMS)],
            "sim_worst": float(max((o / s.vqf).max() for o, s in zip(sim, _SIMS)))}


def _margin(r: dict, vqf: np.ndarray, idx: np.ndarray) -> float:
    b = np.asarray(r["broad"])[idx]
    ratio = b.sum() / vqf[idx].sum()
    nees = float(np.mean(np.asarray(r["nees"])[idx]))
    if not 0.5 <= nees <= 2.0 or (b / vqf[idx]).max() > 2.0:
        return -np.inf
    return min(0.9 - ratio, 0.8 - max(r["sim_ratio"]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--broad", type=Path, default=HERE.parents[1] / "shared/data/broad")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--grid", type=json.loads, default=GRID, help="the grid, as JSON")
    args = ap.parse_args()
    _TRIALS.extend(load_trials(args.broad))
    _SIMS.extend(SimSet(m, r, SEEDS, 20.0) for m, r in MODELS)
    vqf = np.array([broad_metrics(peerlib.run_vqf(t.ts, t.accel, t.gyro, None), t.quat,
                                  t.scored).inclination for t in _TRIALS])
    keys = list(args.grid)
    points = [dict(zip(keys, v)) for v in itertools.product(*args.grid.values())]
    with mp.Pool(args.jobs) as pool:
        rows = pool.map(_point, points)
    everything = np.arange(len(_TRIALS))
    for r in sorted(rows, key=lambda r: -_margin(r, vqf, everything)):
        b = np.asarray(r["broad"])
        print(f"margin {_margin(r, vqf, everything):+.3f}  BROAD {b.sum() / vqf.sum():.3f}× VQF "
              f"(worst trial {(b / vqf).max():.2f}×), NEES/2 {np.mean(r['nees']):.2f}, "
              f"simulator {', '.join(f'{x:.2f}' for x in r['sim_ratio'])}× VQF "
              f"(worst run {r['sim_worst']:.2f}×)  {json.dumps(r['kw'])}")
    held, picks = [], []
    for t in everything:
        rest = everything[everything != t]
        best = max(rows, key=lambda r: _margin(r, vqf, rest))
        picks.append(json.dumps(best["kw"]))
        held.append(best["broad"][t])
    held = np.array(held)
    print(f"\nleave one trial out: held-out BROAD {held.sum() / vqf.sum():.3f}× VQF, per trial "
          + " ".join(f"{t.number:02d} {h / v:.2f}" for t, h, v in zip(_TRIALS, held, vqf))
          + f"; {len(set(picks))} distinct grid point(s) chosen")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
