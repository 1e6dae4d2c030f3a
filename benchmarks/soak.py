"""Soak benchmark: a simulated hour at 100 Hz through the filter, with health checks and
resident-memory samples (docs/reliability.md).

    .venv/bin/python benchmarks/soak.py                    # OrientationUKF, one hour
    .venv/bin/python benchmarks/soak.py --nodes            # also player -> ukf, one process
    .venv/bin/python benchmarks/soak.py --minutes 2 --check-every 100

The motion is the simulator's built-in hand-held trajectory (``core.sim.simulate``:
``builtin_trajectory`` + ``ImuModel``: raw 10-bit counts with noise, bias random walks,
lever arm and quantisation) without a camera or a fault, generated in 10 s chunks while the
filter runs (so the stream, not a preloaded array, is what is measured), calibrated with the
simulator's true calibration. Every ``--check-every`` samples the filter state is checked:
covariance finite, symmetric and positive definite (Cholesky), quaternion unit
(:func:`ukf_orientation.core.filter.ukf.healthy`). RSS is read from ``/proc/self/statm`` at
minutes 5, 15, 30 and 60 of simulated time (those within ``--minutes``); the growth is
``RSS(last mark) / RSS(minute 5) - 1``. µs/update is the filter's own time (the generator
is timed apart).

``--nodes`` writes the same simulated hour as ``imuRaw1.mat`` in a temporary folder and
replays it with the player (rate 0) into the ukf node in one process (one executor, real
rclpy, localhost DDS; ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` is forced), sampling RSS
and the ukf node's filter health at the same marks / intervals. Not a test: the suite runs
:func:`soak_core` and :func:`soak_nodes` for a few simulated minutes (``test/test_soak.py``).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from ukf_orientation.core.data.calibration import ACCEL_ROWS, GYRO_ROWS  # noqa: E402
from ukf_orientation.core.data.datasets import ADC_MAX  # noqa: E402
from ukf_orientation.core.sim.simulate import (  # noqa: E402
    DEFAULT_T0, ImuModel, _rngs, builtin_trajectory, imu_stamps,
)
from ukf_orientation.core.filter.ukf import OrientationUKF, healthy  # noqa: E402

MARKS_MIN = (5, 15, 30, 60)
CHUNK_S = 10.0
_PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_bytes() -> int:
    """Resident set size of this process (bytes), from /proc/self/statm."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * _PAGE


class ImuStream:
    """The simulated IMU of a ``minutes``-long run, in chunks of ``CHUNK_S`` seconds:
    ``(ts, counts (n, 6))`` raw counts in file row order, and ``calibration`` (the true one)
    to turn them into SI. Deterministic for a seed."""

    def __init__(self, minutes: float, seed: int = 1, rest: float = 4.0) -> None:
        self.duration = 60.0 * float(minutes)
        rngs = _rngs(seed)
        self.trajectory = builtin_trajectory(self.duration, rest=rest, rng=rngs["trajectory"])
        self.model = ImuModel().perturbed(rngs["sensor"])
        self.calibration = self.model.calibration()
        self._rng = rngs["imu"]
        self.t0 = DEFAULT_T0 + seed
        self.ts = imu_stamps(self.duration, self._rng, self.t0)
        self._gb = np.asarray(self.model.gyro_bias, dtype=np.float64)
        self._ab = np.asarray(self.model.accel_bias, dtype=np.float64)

    def __len__(self) -> int:
        return int(self.ts.size)

    def chunks(self):
        m, rng = self.model, self._rng
        edges = np.searchsorted(self.ts, self.t0 + np.arange(0.0, self.duration + CHUNK_S,
                                                             CHUNK_S))
        prev_t = 0.0
        for i0, i1 in zip(edges[:-1], edges[1:]):
            if i1 <= i0:
                continue
            ts = self.ts[i0:i1]
            t = ts - self.t0
            n = t.size
            omega = self.trajectory.body_rate(t)
            force = self.trajectory.specific_force(t, m.lever_arm)
            dt = np.diff(t, prepend=prev_t)
            prev_t = float(t[-1])

            def walk(start, sd):
                steps = rng.normal(0.0, 1.0, (n, 3)) * (sd * np.sqrt(dt))[:, None]
                return start + np.cumsum(steps, axis=0)
            gb = walk(self._gb, m.gyro_bias_walk)
            ab = walk(self._ab, m.accel_bias_walk)
            self._gb, self._ab = gb[-1].copy(), ab[-1].copy()
            counts = np.empty((n, 6))
            counts[:, list(GYRO_ROWS)] = gb + omega / m.gyro_scale + rng.normal(0.0, m.gyro_noise,
                                                                              (n, 3))
            counts[:, list(ACCEL_ROWS)] = ab + force / m.accel_scale + rng.normal(
                0.0, m.accel_noise, (n, 3))
            yield ts, np.clip(np.rint(counts), 0, ADC_MAX)


def _check(f: OrientationUKF, report: dict) -> None:
    report["health_checks"] += 1
    ok = healthy(f.q, f.x, f.P)
    if ok:
        ev = np.linalg.eigvalsh(f.P)
        report["min_eigenvalue"] = min(report["min_eigenvalue"], float(ev[0]))
        report["max_eigenvalue"] = max(report["max_eigenvalue"], float(ev[-1]))
        report["max_unit_error"] = max(report["max_unit_error"], abs(float(f.q @ f.q) - 1.0))
    else:
        report["health_failures"] += 1


def _new_report(kind: str, minutes: float, check_every: int) -> dict:
    return {"kind": kind, "simulated_minutes": minutes, "check_every": check_every,
            "samples": 0, "health_checks": 0, "health_failures": 0,
            "min_eigenvalue": float("inf"), "max_eigenvalue": 0.0, "max_unit_error": 0.0,
            "rss_mb": {}, "rss_growth_pct": None}


def _finish(report: dict) -> dict:
    marks = report["rss_mb"]
    if "5" in marks and len(marks) > 1:
        last = marks[max(marks, key=int)]
        report["rss_growth_pct"] = 100.0 * (last / marks["5"] - 1.0)
    return report


def soak_core(minutes: float = 60.0, check_every: int = 1000, seed: int = 1,
              marks=MARKS_MIN, use_kernel: bool | None = None) -> dict:
    """Stream ``minutes`` of simulated IMU through :class:`OrientationUKF`; the report."""
    stream = ImuStream(minutes, seed)
    cal = stream.calibration
    f = OrientationUKF(use_kernel=use_kernel)
    report = _new_report("OrientationUKF", minutes, check_every)
    marks_s = [(m, stream.t0 + 60.0 * m) for m in marks if m <= minutes]
    filter_s = 0.0
    k = 0
    t_wall = time.perf_counter()
    first = True
    for ts, counts in stream.chunks():
        accel, gyro = cal.accel(counts), cal.gyro(counts)
        i0 = 0
        if first:   # the first update loads (or compiles) the numba kernel: timed apart
            t = time.perf_counter()
            f.update(ts[0], accel[0], gyro[0], True)
            report["first_update_s"] = time.perf_counter() - t
            first, i0, k = False, 1, 1
        t = time.perf_counter()
        update = f.update
        for i in range(i0, ts.size):
            update(ts[i], accel[i], gyro[i], True)
            k += 1
            if k % check_every == 0:
                filter_s += time.perf_counter() - t
                _check(f, report)
                t = time.perf_counter()
        filter_s += time.perf_counter() - t
        while marks_s and ts[-1] >= marks_s[0][1]:
            report["rss_mb"][str(marks_s.pop(0)[0])] = rss_bytes() / 2 ** 20
    for m, _ in marks_s:          # the last stamp falls just short of the final minute
        report["rss_mb"][str(m)] = rss_bytes() / 2 ** 20
    _check(f, report)
    report.update(samples=k, counters=vars(f.counters).copy(),
                  us_per_update=1e6 * filter_s / max(k - 1, 1),
                  wall_s=time.perf_counter() - t_wall,
                  resets=f.counters.resets)
    return _finish(report)


def write_imu_mat(path: Path, stream: ImuStream) -> int:
    """The whole stream as an ``imuRawN.mat`` (vals 6×N uint16, ts 1×N); returns N."""
    import scipy.io

    vals = np.empty((6, len(stream)), dtype=np.uint16)
    i = 0
    for ts, counts in stream.chunks():
        vals[:, i:i + ts.size] = counts.T
        i += ts.size
    scipy.io.savemat(str(path), {"vals": vals, "ts": stream.ts[None, :]})
    return i


def soak_nodes(minutes: float = 60.0, check_every: int = 1000, seed: int = 1,
               marks=MARKS_MIN, workdir: Path | None = None, timeout: float | None = None) -> dict:
    """The same simulated run through player (rate 0) → ukf node in one process."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_STATIC_PEERS"] = ""
    import rclpy
    import rclpy.context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from ukf_orientation.nodes.player_node import PlayerNode
    from ukf_orientation.nodes.ukf_node import UkfNode

    report = _new_report("player -> ukf node (one process)", minutes, check_every)
    tmp = None
    if workdir is None:
        tmp = tempfile.TemporaryDirectory(prefix="soak_")
        workdir = Path(tmp.name)
    stream = ImuStream(minutes, seed)
    path = Path(workdir) / "imuRaw1.mat"
    t = time.perf_counter()
    n = write_imu_mat(path, stream)
    cal_path = Path(workdir) / "true_calibration.yaml"
    stream.calibration.save(cal_path)
    report["generate_s"] = time.perf_counter() - t
    marks_s = [(m, stream.t0 + 60.0 * m) for m in marks if m <= minutes]
    ts = stream.ts
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    ns = f"/soak_{os.getpid()}"
    try:
        ukf = UkfNode(context=ctx, namespace=ns)
        player = PlayerNode(context=ctx, namespace=ns, parameter_overrides=[
            Parameter("imu_file", value=str(path)), Parameter("rate", value=0.0),
            Parameter("calibration_file", value=str(cal_path)),
            Parameter("publish_clock", value=False)])
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(ukf)
        ex.add_node(player)
        next_check = check_every
        t_wall = time.perf_counter()
        deadline = None if timeout is None else t_wall + timeout
        while not player.finished.done():
            ex.spin_once(timeout_sec=0.1)
            got = ukf.received
            if got >= next_check:
                next_check += check_every
                _check(ukf.ukf, report)
            while marks_s and got and ts[min(got, n) - 1] >= marks_s[0][1]:
                report["rss_mb"][str(marks_s.pop(0)[0])] = rss_bytes() / 2 ** 20
            if deadline is not None and time.perf_counter() > deadline:
                break
        end = time.perf_counter() + 10.0
        while ukf.received < player.counts["imu/data_raw"] and time.perf_counter() < end:
            ex.spin_once(timeout_sec=0.05)
        wall = time.perf_counter() - t_wall
        for m, _ in marks_s:
            report["rss_mb"][str(m)] = rss_bytes() / 2 ** 20
        _check(ukf.ukf, report)
        report.update(samples=n, published_by_player=player.counts["imu/data_raw"],
                      counters=ukf.counters(), wall_s=wall,
                      us_per_sample_end_to_end=1e6 * wall / max(ukf.received, 1),
                      resets=ukf.ukf.counters.resets)
        ex.shutdown()
        player.destroy_node()
        ukf.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
        if tmp is not None:
            tmp.cleanup()
    return _finish(report)


def _print(report: dict) -> None:
    r = dict(report)
    marks = ", ".join(f"min {k}: {v:.1f} MB" for k, v in r.pop("rss_mb").items())
    print(f"== {r.pop('kind')}: {r['samples']} samples ({r['simulated_minutes']:g} simulated "
          f"minutes)")
    print(f"   RSS {marks or '(no marks)'}; growth from minute 5: "
          + (f"{r['rss_growth_pct']:+.2f} %" if r["rss_growth_pct"] is not None else "n/a"))
    print(f"   health checks {r['health_checks']} (every {r['check_every']} samples), "
          f"failures {r['health_failures']}, resets {r['resets']}; P eigenvalues "
          f"[{r['min_eigenvalue']:.3g}, {r['max_eigenvalue']:.3g}], max |q|²-1 "
          f"{r['max_unit_error']:.2g}")
    if "us_per_update" in r:
        print(f"   {r['us_per_update']:.2f} µs/update (filter only), wall {r['wall_s']:.1f} s")
    else:
        print(f"   {r['us_per_sample_end_to_end']:.1f} µs/sample end to end (player + ukf node "
              f"+ DDS), wall {r['wall_s']:.1f} s, generating the file {r['generate_s']:.1f} s")
    print(f"   counters: {r['counters']}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0, help="simulated minutes (60)")
    ap.add_argument("--check-every", type=int, default=1000,
                    help="health check every N samples (1000)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--nodes", action="store_true",
                    help="also player -> ukf node in one process")
    ap.add_argument("--json", type=Path, help="write the reports as JSON")
    a = ap.parse_args(argv)
    if not (0.5 <= a.minutes <= 600):
        ap.error("--minutes must be in [0.5, 600]")
    if a.check_every < 1:
        ap.error("--check-every must be >= 1")
    reports = [soak_core(a.minutes, a.check_every, a.seed)]
    _print(reports[-1])
    if a.nodes:
        reports.append(soak_nodes(a.minutes, a.check_every, a.seed))
        _print(reports[-1])
    if a.json:
        a.json.write_text(json.dumps(reports, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
