#!/usr/bin/env python3
"""Benchmark the panorama engine (:class:`ukf_orientation.core.panorama.projection.Panorama`).

Prints markdown tables ready for docs/panorama.md (``--json FILE`` also writes the figures).
Nothing here is asserted; the tests check correctness, not speed.

Sections (``--sections cost,loop,truth,real``; default all):

cost
    ms per 320×240 frame into a 1920×960 canvas with blending, on the frames of a
    simulated 100-s set (1,500 frames at 15 fps, the simulator's built-in sweeps at
    several elevations): per-frame time at frames 1–10, 491–510 and 1,491–1,500 (cost vs
    frames already stitched), mean/median/p95 and the total for all 1,500; the numba and the
    OpenCV path; plus single views by elevation (level to a pole in view, the worst case).
loop
    The course-solution way, in the same run: a per-pixel Python loop that, for every
    camera pixel, computes its direction and writes the canvas pixel it falls on (forward
    mapping, nearest pixel, no blending). Timed on a few frames and extrapolated to 1,500.
truth
    The simulated set stitched with the true orientations (Vicon, slerp at the frame
    stamps): PSNR and SSIM against the texture over the covered area (targets: PSNR ≥ 37 dB,
    SSIM ≥ 0.98), also with the filter's and with gyro-integration orientations.
real
    The real IMU sets 1–6 (``../shared/data/ese650``) with a camera rendered from their
    Vicon (the simulator's ``--camera-only --from-vicon``, one texture for all): yaw-aligned
    PSNR / SSIM of the panorama stitched from our filter's orientations (datasheet +
    rest biases, as ``estimate``), next to the Vicon-driven one and to gyro integration
    alone (same calibration, accelerometer-levelled start).

Run: ``.venv/bin/python benchmarks/bench_panorama.py [--quick]`` (``--quick``: 300 frames,
sets 1–2). The machine is shared: times are medians, and the load is printed.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from ukf_orientation.core import quaternion as quat  # noqa: E402
from ukf_orientation.core.data.calibration import Calibration  # noqa: E402
from ukf_orientation.core.data.datasets import load_imu, load_vicon  # noqa: E402
from ukf_orientation.core.panorama.image_metrics import compare_panorama  # noqa: E402
from ukf_orientation.core.panorama.projection import (  # noqa: E402
    Panorama, PinholeCamera, optical_to_world, render_view,
)

CANVAS = (1920, 960)
CAM = PinholeCamera.from_fov(320, 240, 60.0)
DATA_ROOT = HERE.parent.parent / "shared" / "data" / "ese650"
TARGET_MS, TARGET_PSNR, TARGET_SSIM = 3.0, 37.0, 0.98


def note(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def table(head: list[str], rows: list[list]) -> str:
    def fmt(v):
        if isinstance(v, float):
            return f"{v:.2f}" if abs(v) >= 1 or v == 0 else f"{v:.4f}"
        return str(v)
    out = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    out += ["| " + " | ".join(fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(out)


def ypr(yaw_deg, pitch_deg=0.0, roll_deg=0.0):
    return quat.from_euler(np.radians([roll_deg, pitch_deg, yaw_deg]))


# --------------------------------------------------------------------------- data

def simulated_set(duration: float, seed: int = 1):
    """A simulated set with camera, in memory (built-in motion, 4096×2048 texture)."""
    from ukf_orientation.core.sim.simulate import SimulationConfig, simulate
    from ukf_orientation.core.sim.texture import procedural_texture

    t0 = time.perf_counter()
    texture = procedural_texture(4096, 2048, seed=0)
    sim = simulate(SimulationConfig(duration=duration, seed=seed), texture=texture)
    note(f"simulated {duration:g} s, {sim.cam_ts.size} frames in {time.perf_counter() - t0:.1f} s")
    return sim, texture


def frames_of(cam: np.ndarray) -> list[np.ndarray]:
    return [np.ascontiguousarray(cam[:, :, :, i]) for i in range(cam.shape[3])]


def filter_orientations(ts, counts):
    """Our filter as ``estimate`` runs it on a ``.mat`` recording by default: the
    datasheet calibration with rest biases and the ESE650 profile."""
    from ukf_orientation.core.filter.profiles import MAT_PROFILE, profile_params
    from ukf_orientation.core.filter.ukf import estimate, params_for

    cal = Calibration.from_rest(counts, ts)
    accel, gyro, frozen = cal.apply(counts)
    return estimate(ts, accel, gyro, ~frozen, params_for(profile_params(MAT_PROFILE), cal))


def gyro_orientations(ts, counts):
    """Gyro integration alone (same calibration; frozen samples zeroed, as the peers)."""
    from peers import run_gyro

    from ukf_orientation.core.filter.ukf import initial_attitude

    cal = Calibration.from_rest(counts, ts)
    accel, gyro, frozen = cal.apply(counts)
    g = gyro.copy()
    g[frozen] = 0.0
    return run_gyro(ts, accel, g, initial_attitude(accel[0]))


def stitch(frames, qs, use_kernel=None, times: list | None = None) -> Panorama:
    pano = Panorama(CAM, *CANVAS, use_kernel=use_kernel)
    for f, q in zip(frames, qs):
        t = time.perf_counter()
        pano.add(f, q)
        if times is not None:
            times.append(time.perf_counter() - t)
    return pano


def score(pano: Panorama, texture) -> dict:
    c = compare_panorama(pano.image, texture, pano.weight > 0, mask_source="weight > 0")
    return c.as_dict()


# --------------------------------------------------------------------------- sections

def section_cost(frames, qs, results: dict) -> str:
    n = len(frames)
    rows = []
    t0 = time.perf_counter()
    first = Panorama(CAM, *CANVAS)
    t1 = time.perf_counter()
    first.add(frames[0], qs[0])          # numba: compile, or load from its on-disk cache
    t2 = time.perf_counter()
    results["startup"] = {"panorama_init_ms": (t1 - t0) * 1e3, "first_add_ms": (t2 - t1) * 1e3}
    probe = frames[:: max(1, n // 10)][:10]
    probe_q = qs[:: max(1, n // 10)][:10]
    checkpoints = sorted({c for c in (10, 500) if c < n} | {n})
    for label, use_kernel in (("ours (numba loops + cv2.remap)", None),
                              ("ours, OpenCV-only path", False)):
        Panorama(CAM, *CANVAS, use_kernel=use_kernel).add(frames[0], qs[0])   # warm-up
        times: list[float] = []
        probe_ms = {}
        pano = Panorama(CAM, *CANVAS, use_kernel=use_kernel)
        done = 0
        for c in checkpoints:
            for f, q in zip(frames[done:c], qs[done:c]):
                t = time.perf_counter()
                pano.add(f, q)
                times.append(time.perf_counter() - t)
            done = c
            # The same 10 probe frames (spread over the set), timed on a canvas that
            # already holds c frames: the cost does not depend on c.
            pt = []
            for f, q in zip(probe, probe_q):
                t = time.perf_counter()
                pano.add(f, q)
                pt.append(time.perf_counter() - t)
            probe_ms[c] = float(np.median(pt) * 1e3)
        ms = np.asarray(times) * 1e3
        t_all = float(np.sum(times))
        row = [label] + [probe_ms[c] for c in checkpoints] + [
            float(ms.mean()), float(np.median(ms)), float(np.percentile(ms, 95)), t_all]
        rows.append(row)
        results.setdefault("cost", {})[label] = {
            "probe_median_ms_after": {str(c): probe_ms[c] for c in checkpoints},
            "mean_ms": float(ms.mean()), "median_ms": float(np.median(ms)),
            "p95_ms": float(np.percentile(ms, 95)), "max_ms": float(ms.max()),
            "total_s": t_all, "frames": n}
    head = ["engine"] + [f"probe ms/frame after {c} frames" for c in checkpoints] + [
        "mean (all frames)", "median", "p95", f"total {n} frames (s)"]
    out = [table(head, rows),
           f"Start-up: `Panorama(camera, 1920, 960)` {results['startup']['panorama_init_ms']:.0f} ms "
           f"(allocates and touches the canvas planes), first `add` "
           f"{results['startup']['first_add_ms']:.0f} ms (numba compile or cache load)."]
    # Single views by elevation: the worst case is a pole in view (full-width boxes).
    frame = frames[len(frames) // 2]
    vrows = []
    for label, pitch in (("level", 0), ("pitch 30°", -30), ("pitch 45°", -45),
                         ("pitch 60°", -60), ("pitch 70°", -70), ("pitch 80° (pole in view)", -80),
                         ("pitch 90° (pole at centre)", -90)):
        q = [ypr(7.3 * i, pitch, 10 * math.sin(i)) for i in range(60)]
        pano = Panorama(CAM, *CANVAS)
        for qi in q[:3]:
            pano.add(frame, qi)
        t = []
        for qi in q:
            t0 = time.perf_counter()
            covered = pano.add(frame, qi)
            t.append(time.perf_counter() - t0)
        vrows.append([label, float(np.median(t) * 1e3), covered])
        results.setdefault("views", {})[label] = {"median_ms": float(np.median(t) * 1e3),
                                                  "canvas_pixels": int(covered)}
    out.append(table(["view (camera pitch)", "median ms/frame", "canvas pixels covered"], vrows))
    return "\n\n".join(out)


def forward_loop(canvas: np.ndarray, frame: np.ndarray, q) -> None:
    """The course-solution way: every camera pixel → its world direction → the canvas
    pixel it falls on, in a Python loop (nearest pixel, the last write wins)."""
    r = optical_to_world(q).tolist()
    fx, fy, cx, cy = CAM.fx, CAM.fy, CAM.cx, CAM.cy
    width, height = canvas.shape[1], canvas.shape[0]
    two_pi = 2.0 * math.pi
    for j in range(CAM.height):
        y = (j - cy) / fy
        for i in range(CAM.width):
            x = (i - cx) / fx
            n = math.sqrt(x * x + y * y + 1.0)
            dx = (r[0][0] * x + r[0][1] * y + r[0][2]) / n
            dy = (r[1][0] * x + r[1][1] * y + r[1][2]) / n
            dz = (r[2][0] * x + r[2][1] * y + r[2][2]) / n
            lam = math.atan2(dy, dx)
            phi = math.asin(max(-1.0, min(1.0, dz)))
            u = int((math.pi - lam) * width / two_pi) % width
            v = min(int((math.pi / 2 - phi) * height / math.pi), height - 1)
            canvas[v, u] = frame[j, i]


def section_loop(frames, qs, results: dict, n_loop: int = 3) -> str:
    canvas = np.zeros((CANVAS[1], CANVAS[0], 3), np.uint8)
    t = []
    for f, q in list(zip(frames, qs))[:n_loop]:
        t0 = time.perf_counter()
        forward_loop(canvas, f, q)
        t.append(time.perf_counter() - t0)
    loop_ms = float(np.median(t) * 1e3)
    ours = results["cost"]["ours (numba loops + cv2.remap)"]
    n = ours["frames"]
    rows = [["per-pixel Python loop (forward, nearest, no blending)", loop_ms,
             loop_ms * 1500 / 1e3 / 60.0, 1.0],
            ["ours (inverse remap over the footprint boxes, feather blend)", ours["mean_ms"],
             ours["mean_ms"] * 1500 / 1e3 / 60.0, loop_ms / ours["mean_ms"]]]
    results["loop"] = {"median_ms": loop_ms, "frames_timed": n_loop,
                       "speedup_vs_loop": loop_ms / ours["mean_ms"]}
    return (table(["method", "ms/frame", "min per 1,500 frames", "speed-up"], rows)
            + f"\n\nLoop timed on {n_loop} frames of the same run (ours: mean over {n}).")


def section_truth(sim, texture, frames, results: dict) -> str:
    rows = []
    vic_q = quat.from_matrix(sim.vicon_rots)
    sources = {
        "true (Vicon, slerp at the frame stamps)": quat.interpolate(sim.vicon_ts, vic_q, sim.cam_ts),
        "our filter": quat.interpolate(sim.imu_ts, filter_orientations(sim.imu_ts, sim.counts),
                                  sim.cam_ts),
        "gyro integration": quat.interpolate(sim.imu_ts, gyro_orientations(sim.imu_ts, sim.counts),
                                        sim.cam_ts),
    }
    for label, q in sources.items():
        r = score(stitch(frames, q), texture)
        rows.append([label, f"{100 * r['coverage']:.1f}%", r["psnr"], r["ssim"], r["psnr_aligned"],
                     r["ssim_aligned"], r["shift_deg"]])
        results.setdefault("truth", {})[label] = r
    return table(["orientations", "coverage", "PSNR dB", "SSIM", "PSNR yaw-aligned",
                  "SSIM yaw-aligned", "yaw shift °"], rows)


def section_real(sets: list[int], results: dict) -> str:
    from ukf_orientation.core.sim.simulate import camera_for_recording
    from ukf_orientation.core.sim.texture import procedural_texture

    texture = procedural_texture(4096, 2048, seed=0)
    rows = []
    for n in sets:
        imu_path = DATA_ROOT / "imu" / f"imuRaw{n}.mat"
        vic_path = DATA_ROOT / "vicon" / f"viconRot{n}.mat"
        if not (imu_path.is_file() and vic_path.is_file()):
            note(f"set {n}: missing under {DATA_ROOT}, skipped")
            continue
        t0 = time.perf_counter()
        ct, cam = camera_for_recording(vic_path, texture, imu_path=imu_path, fps=15.0, seed=n)
        frames = frames_of(cam)
        del cam
        imu, vic = load_imu(imu_path), load_vicon(vic_path)
        span = lambda ts: (ct >= ts[0]) & (ct <= ts[-1])  # noqa: E731
        ok = span(imu.ts) & span(vic.ts)
        frames = [f for f, k in zip(frames, ok) if k]
        cts = ct[ok]
        r_row = {}
        for label, (ts, q) in {
            "Vicon": (vic.ts, vic.quats),
            "our filter": (imu.ts, filter_orientations(imu.ts, imu.counts)),
            "gyro only": (imu.ts, gyro_orientations(imu.ts, imu.counts)),
        }.items():
            r_row[label] = score(stitch(frames, quat.interpolate(ts, q, cts)), texture)
        results.setdefault("real", {})[str(n)] = r_row
        rows.append([n, len(frames)] + [r_row[k]["psnr_aligned"] for k in ("our filter", "Vicon", "gyro only")]
                    + [r_row[k]["ssim_aligned"] for k in ("our filter", "Vicon", "gyro only")]
                    + [r_row["our filter"]["shift_deg"]])
        note(f"set {n}: {len(frames)} frames, {time.perf_counter() - t0:.1f} s")
    if rows:
        mean = ["mean", sum(r[1] for r in rows)] + [float(np.mean([r[k] for r in rows]))
                                                    for k in range(2, 8)] + [""]
        rows.append(mean)
    return table(["set", "frames", "PSNR ours", "PSNR Vicon", "PSNR gyro", "SSIM ours",
                  "SSIM Vicon", "SSIM gyro", "ours: yaw shift °"], rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sections", default="cost,loop,truth,real")
    ap.add_argument("--quick", action="store_true", help="300 frames, real sets 1-2")
    ap.add_argument("--sets", default="1,2,3,4,5,6", help="real sets (default 1-6)")
    ap.add_argument("--json", type=Path, help="write the figures as JSON")
    args = ap.parse_args(argv)
    sections = [s.strip() for s in args.sections.split(",") if s.strip()]
    results: dict = {"canvas": list(CANVAS), "camera": [CAM.width, CAM.height, 60.0],
                     "cv2_threads": cv2.getNumThreads(), "load_avg_start": os.getloadavg()}
    out = [f"Canvas {CANVAS[0]}×{CANVAS[1]}, frames 320×240 (60° FOV); OpenCV "
           f"{cv2.__version__} with {cv2.getNumThreads()} threads; "
           f"load average at start {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores."]
    misses = []
    if {"cost", "loop", "truth"} & set(sections):
        sim, texture = simulated_set(20.0 if args.quick else 100.0)
        frames = frames_of(sim.cam)
        qs = sim.cam_orientation
    if "cost" in sections or "loop" in sections:
        out.append("### (a) cost per frame\n\n" + section_cost(frames, qs, results))
        mean = results["cost"]["ours (numba loops + cv2.remap)"]["mean_ms"]
        worst = max(v["median_ms"] for v in results["views"].values())
        if mean > TARGET_MS:
            misses.append(f"mean {mean:.2f} ms/frame > {TARGET_MS} ms")
        if worst > TARGET_MS:
            misses.append(f"worst single-view median {worst:.2f} ms/frame > {TARGET_MS} ms")
    if "loop" in sections:
        out.append("### (b) per-pixel Python loop baseline\n\n" + section_loop(frames, qs, results))
    if "truth" in sections:
        out.append("### (c) simulated set, true orientations\n\n"
                   + section_truth(sim, texture, frames, results))
        t = results["truth"]["true (Vicon, slerp at the frame stamps)"]
        if t["psnr"] < TARGET_PSNR or t["ssim"] < TARGET_SSIM:
            misses.append(f"true orientations: PSNR {t['psnr']:.2f} dB / SSIM {t['ssim']:.4f} "
                          f"(targets {TARGET_PSNR} dB / {TARGET_SSIM})")
    if "real" in sections:
        sets = [1, 2] if args.quick else [int(s) for s in args.sets.split(",")]
        out.append("### (d) real IMU sets, camera rendered from their Vicon (yaw-aligned)\n\n"
                   + section_real(sets, results))
    results["load_avg_end"] = os.getloadavg()
    out.append("Targets: ≤ 3 ms per frame; PSNR ≥ 37 dB and SSIM ≥ 0.98 with the true "
               "orientations. " + ("Missed: " + "; ".join(misses) + "." if misses
                                   else "All met in this run."))
    print("\n\n".join(out))
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
