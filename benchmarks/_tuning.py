"""Shared by the tuning scripts: simulated runs, VQF's best score per run, our score, and a
coordinate search over a parameter grid (development only)."""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import peers as peerlib  # noqa: E402

from ukf_orientation.core.data.evaluation import tilt_angle  # noqa: E402
from ukf_orientation.core.sim.motions import MOTIONS, motion  # noqa: E402
from ukf_orientation.core.sim.sensors import sample_imu, sensor  # noqa: E402
from ukf_orientation.core.filter.ukf import estimate, initial_attitude  # noqa: E402

VQF_TAUS = (0.5, 1.0, 2.0, 3.0, 5.0, 8.0)


def incl(q, q_true) -> float:
    return float(np.degrees(np.sqrt(np.mean(tilt_angle(q, q_true) ** 2))))


class SimSet:
    """The runs of one sensor model at one rate (every motion × ``seeds``) and VQF's
    scores there at its best ``tauAcc`` for the model."""

    def __init__(self, model: str, rate: float, seeds, duration: float = 40.0, spec=None):
        self.name = f"{model}@{rate:g}"
        spec = spec or sensor(model, rate)
        self.runs = [sample_imu(motion(m, duration, seed=sd), spec, seed=sd)
                     for m in MOTIONS for sd in seeds]
        by_tau = {t: [incl(peerlib.run_vqf(r.ts, r.accel, r.gyro, initial_attitude(r.accel[0]),
                                           tauAcc=t), r.orientation) for r in self.runs]
                  for t in VQF_TAUS}
        self.tau = min(by_tau, key=lambda t: np.mean(by_tau[t]))
        self.vqf = np.array(by_tau[self.tau])

    def ours(self, params) -> np.ndarray:
        return np.array([incl(estimate(r.ts, r.accel, r.gyro, None, params), r.orientation)
                         for r in self.runs])


def coordinate_search(start: dict, grid: dict, objective, rounds: int = 2, log=print) -> dict:
    """Change one parameter at a time to the grid value that lowers ``objective(kw)``
    (a float, or a tuple whose first element is the float), ``rounds`` passes."""
    def value(kw):
        o = objective(kw)
        return o if isinstance(o, float) else o[0]

    cur, best = dict(start), value(start)
    log(f"start {best:.4f}")
    for rnd in range(rounds):
        t0 = time.perf_counter()
        for name, values in grid.items():
            for v in values:
                if cur.get(name) == v:
                    continue
                kw = dict(cur, **{name: v})
                try:
                    o = value(kw)
                except Exception as exc:  # noqa: BLE001 - a parameter set the filter refuses
                    log(f"  {name}={v}: {exc}")
                    continue
                if o < best - 1e-4:
                    best, cur = o, kw
                    log(f"  {name}={v}: {o:.4f}")
        log(f"round {rnd + 1}: {best:.4f} ({time.perf_counter() - t0:.0f} s)")
    return cur
