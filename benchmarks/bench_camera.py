"""The camera in the loop: ``ukf-orientation run`` with defaults, fused against the IMU
alone and against the camera alone (prints figures; asserts nothing).

For each set of a data root with camera frames (default ``out/ese650-cam``: the real
ESE650 IMU and Vicon of sets 1–6 with a camera rendered from the Vicon track, made by
``make ese650-cam``), the whole pipeline runs twice as a user would run it:

* **fused**: ``run DATA --set N --out DIR --record BAG`` (defaults: the ukf fuses the
  stitcher's registrations);
* **IMU alone**: the same with ``use_camera: false`` for the ukf (a parameters file);

and the recorded ``orientation`` stream is scored against the Vicon truth, as is the
stitcher's ``camera/orientation`` of the fused run (**camera alone**: the bound to reach).
Figures (degrees, RMS over the Vicon samples inside the run):

* the truth without its marker glitches (as the renderer took it, and where Vicon's
  rotation disagrees with the gyro's by more than 3° over 0.1 s: :func:`_glitch_free`);
  ``*_lag``: also with
  Vicon's lag to the IMU clock removed (``calibration_fit.estimate_time_offset``: 23 ms
  on sets 1–2, 2–7 ms on the others): the camera, rendered from Vicon, shares that lag,
  the filter's output is at the IMU's time;
* ``aligned``: after the one constant world rotation that best maps the stream onto the
  truth (the panorama frame's and the Vicon's frames differ by one);
* ``total`` / ``tilt``: with only the initial heading removed (first second), as
  ``evaluate`` scores;
* ``aligned2``: after one constant world rotation *and* one constant body rotation
  (``two_sided_alignment``): the IMU's axes and the Vicon markers' differ by 0.5–0.9° on
  this board, which the camera (rendered in the markers' frame) does not share and no
  estimate of the IMU's attitude can remove; ``tilt_body``: the tilt with that body
  rotation removed (``body_deg`` its angle);

``--cost``: instead, the cost of the camera in the filter on one core (no images: a
simulated consumer IMU, 20 s of slow motion, a frame every 1/15 s given some samples
late): a camera update with its re-filtering (median, p95) and an IMU sample with the
history beside the bare filter's, at 100 Hz and 1 kHz.

Usage: ``.venv/bin/python benchmarks/bench_camera.py [DATA_ROOT] [--sets 1,2,...]
[--json FILE] [--cost]``. DDS discovery stays on this machine.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_STATIC_PEERS"] = ""
os.environ.setdefault("ROS_DOMAIN_ID", "65")

import numpy as np  # noqa: E402

from ukf_orientation.core import quaternion as quat  # noqa: E402
from ukf_orientation.core.data.datasets import get_set  # noqa: E402
from ukf_orientation.core.data.evaluation import evaluate, two_sided_alignment  # noqa: E402
from ukf_orientation.core.data.calibration_fit import estimate_time_offset  # noqa: E402
from ukf_orientation.core.panorama.registration import rms_angle_after_alignment  # noqa: E402
# The renderer's own glitch filter: the camera was rendered from the Vicon track without
# its marker glitches, and a glitch in the truth (15° on set 2 for 1 s) is no error of
# either estimate.
from ukf_orientation.core.sim.simulate import _deglitch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CLI = Path(sys.executable).with_name("ukf-orientation")


def _read_topic(bag: Path, topic: str):
    """(stamps s, quaternions w x y z) of a QuaternionStamped topic of ``bag``."""
    from rosbags.highlevel import AnyReader

    ts, qs = [], []
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        for conn, _, raw in reader.messages(connections=conns):
            m = reader.deserialize(raw, conn.msgtype)
            ts.append(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9)
            o = m.quaternion
            qs.append([o.w, o.x, o.y, o.z])
    return np.asarray(ts), np.asarray(qs).reshape(-1, 4)


def _run(data: Path, number: int, work: Path, camera: bool) -> tuple[Path, float]:
    out = work / f"{'fused' if camera else 'imu'}{number}"
    cmd = [str(CLI), "run", str(data), "--set", str(number), "--out", str(out),
           "--record", str(out / "bag")]
    if not camera:
        params = work / "no_camera.yaml"
        params.write_text("ukf:\n  ros__parameters:\n    use_camera: false\n")
        cmd += ["--params-file", str(params)]
    t0 = time.monotonic()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return out / "bag", time.monotonic() - t0


def _glitch_free(vicon, imu, lag: float) -> tuple[np.ndarray, np.ndarray]:
    """The Vicon truth without its marker glitches: the renderer's filter
    (``_deglitch``), then every sample within 0.5 s of one where Vicon's rotation over
    0.1 s differs from the gyro's (calibrated, bias at rest removed; where the gyro is
    valid) by more than 3° — a glitch of several frames (14° for 0.6 s on set 2 at 35 s)
    that the camera, rendered from the same track, shows too. Neither estimate is scored
    there."""
    from ukf_orientation.core.data.calibration import Calibration

    ts, qs = _deglitch(vicon.ts, vicon.quats)
    cal = Calibration.from_rest(imu.counts, imu.ts)
    _, gyro, frozen = cal.apply(imu.counts)
    t = ts - lag
    inside = (t >= imu.ts[0] + 0.05) & (t <= imu.ts[-1] - 0.05)
    # the gyro's rotation over [t - 0.05, t + 0.05]: its rate integrated (magnitude)
    rate = np.linalg.norm(gyro, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(imu.ts))])
    a = np.interp(t - 0.05, imu.ts, cum)
    b = np.interp(t + 0.05, imu.ts, cum)
    fz = np.interp(t, imu.ts, frozen.astype(float)) > 0.0
    va = quat.interpolate(ts, qs, np.clip(ts - 0.05, ts[0], ts[-1]))
    vb = quat.interpolate(ts, qs, np.clip(ts + 0.05, ts[0], ts[-1]))
    seen = quat.angle_between(va, vb)
    bad = inside & ~fz & (np.degrees(np.abs(seen - (b - a))) > 3.0)
    near = np.zeros(ts.size, bool)
    for k in np.flatnonzero(bad):
        near |= np.abs(ts - ts[k]) < 0.5
    return ts[~near], qs[~near]


def _truth_jitter(truth, imu, lag: float) -> tuple[float, float]:
    """How far the truth's step between consecutive samples is from the gyro's over the
    same interval (degrees per step, median and 90th percentile; datasheet scales, bias at
    rest): the motion capture's own noise, which a camera rendered from it shares and a
    filter following the gyro does not."""
    from ukf_orientation.core.data.calibration import Calibration

    ts, qs = truth
    t = ts - lag
    _, gyro, frozen = Calibration.from_rest(imu.counts, imu.ts).apply(imu.counts)
    d = np.diff(t)
    mid = 0.5 * (t[1:] + t[:-1])
    ok = (d > 0.0) & (d < 0.03) & (mid > imu.ts[0]) & (mid < imu.ts[-1]) & ~(
        np.interp(mid, imu.ts, frozen.astype(float)) > 0.0)
    step = quat.to_rotvec(quat.multiply(quat.conjugate(qs[:-1]), qs[1:]))
    g = np.stack([np.interp(mid, imu.ts, gyro[:, c]) for c in range(3)], axis=1)
    e = np.degrees(np.linalg.norm(step - g * d[:, None], axis=1))[ok]
    return float(np.median(e)), float(np.percentile(e, 90))


def _scores(ts, qs, truth, lag: float = 0.0) -> dict:
    """``truth``: (stamps, quaternions); ``lag``: seconds the truth's stamps are late."""
    ok = np.isfinite(qs).all(axis=1)
    ts, qs = ts[ok], qs[ok]
    vt, vq = truth[0] - lag, truth[1]
    inside = (vt >= ts[0]) & (vt <= ts[-1])
    qe = quat.interpolate(ts, qs, vt[inside])
    aligned, _, _ = rms_angle_after_alignment(qe, vq[inside])
    m, _ = evaluate(ts, qs, vt, vq)
    _, body, ang = two_sided_alignment(qe, vq[inside])
    mb, _ = evaluate(ts, quat.multiply(qs, body), vt, vq)
    return {"aligned": aligned, "total": m.total, "tilt": m.tilt,
            "aligned2": float(np.degrees(np.sqrt(np.mean(ang ** 2)))),
            "tilt_body": mb.tilt,
            "body_deg": float(np.degrees(quat.angle_between(body, quat.identity())))}


def cost() -> None:
    """Print the camera's cost in the filter (see the module text)."""
    from ukf_orientation.core.filter.delayed import DelayedFilter
    from ukf_orientation.core.filter.ukf import OrientationUKF
    from ukf_orientation.core.sim.motions import motion
    from ukf_orientation.core.sim.sensors import filter_params_for, sample_imu, sensor

    p = filter_params_for(sensor("consumer"))
    for rate, delay in ((100, 5), (100, 20), (1000, 50)):
        r = sample_imu(motion("slow", 20.0, seed=1), sensor("consumer", float(rate)), seed=1)
        f, bare = DelayedFilter(OrientationUKF(p)), OrientationUKF(p)
        every = rate // 15
        cam_t, imu_t, bare_t, pending = [], [], [], []
        for i in range(len(r.ts)):
            t0 = time.perf_counter()
            f.update(r.ts[i], r.accel[i], r.gyro[i])
            imu_t.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            bare.update(r.ts[i], r.accel[i], r.gyro[i])
            bare_t.append(time.perf_counter() - t0)
            if i % every == 3:
                pending.append((i + delay, r.ts[i], r.orientation[i]))
            while pending and pending[0][0] <= i:
                _, t, q = pending.pop(0)
                t0 = time.perf_counter()
                f.add_rotation(t, q)
                cam_t.append(time.perf_counter() - t0)
        print(f"{rate} Hz, frames {delay} samples late: camera update median "
              f"{1e3 * np.median(cam_t):.2f} ms, p95 {1e3 * np.percentile(cam_t, 95):.2f} ms; "
              f"IMU sample {1e6 * np.median(imu_t):.1f} µs (bare filter "
              f"{1e6 * np.median(bare_t):.1f} µs)", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="?", type=Path, default=ROOT / "out" / "ese650-cam")
    ap.add_argument("--sets", default="1,2,3,4,5,6")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--cost", action="store_true",
                    help="only the camera's cost in the filter (no data needed)")
    args = ap.parse_args(argv)
    if args.cost:
        cost()
        return 0
    if not (args.data / "cam").is_dir():
        print(f"no camera frames under {args.data}: make ese650-cam first")
        return 2
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for n in (int(s) for s in args.sets.split(",")):
            ds = get_set(args.data, n)
            vicon = ds.vicon()
            lag, _ = estimate_time_offset(ds.imu(), vicon)
            truth = _glitch_free(vicon, ds.imu(), lag)
            bag_f, sec_f = _run(args.data, n, work, True)
            bag_i, sec_i = _run(args.data, n, work, False)
            fused = _read_topic(bag_f, "/orientation")
            imu = _read_topic(bag_i, "/orientation")
            cam = _read_topic(bag_f, "/camera/orientation")
            rows[n] = {"imu": _scores(*imu, truth), "fused": _scores(*fused, truth),
                       "camera": _scores(*cam, truth), "vicon_lag": lag,
                       "imu_lag": _scores(*imu, truth, lag),
                       "fused_lag": _scores(*fused, truth, lag),
                       "seconds_fused": sec_f, "seconds_imu": sec_i,
                       "truth_jitter_deg": _truth_jitter(truth, ds.imu(), lag)}
            r = rows[n]
            print(f"set {n}: aligned imu {r['imu']['aligned']:.3f} fused "
                  f"{r['fused']['aligned']:.3f} camera {r['camera']['aligned']:.3f} | total "
                  f"imu {r['imu']['total']:.2f} fused {r['fused']['total']:.2f} | tilt imu "
                  f"{r['imu']['tilt']:.2f} fused {r['fused']['tilt']:.2f} | two-sided, lag "
                  f"removed: fused {r['fused_lag']['aligned2']:.3f} (body "
                  f"{r['fused_lag']['body_deg']:.2f}°) | Vicon step noise "
                  f"{r['truth_jitter_deg'][0]:.2f}/{r['truth_jitter_deg'][1]:.2f}° | "
                  f"{sec_f:.0f} s / "
                  f"{sec_i:.0f} s", flush=True)
    keys = [(a, b) for a in ("imu", "fused", "camera", "imu_lag", "fused_lag")
            for b in ("aligned", "total", "tilt", "aligned2", "tilt_body", "body_deg")]
    mean = {f"{a} {b}": float(np.mean([r[a][b] for r in rows.values()])) for a, b in keys}
    print("mean: " + ", ".join(f"{k} {v:.3f}" for k, v in mean.items()))
    if args.json:
        sys.path.insert(0, str(Path(__file__).parent))
        from bench_real import write_json

        write_json(args.json, {"sets": rows, "mean": mean})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
