#!/usr/bin/env python3
"""Benchmark the image registration (:mod:`ukf_orientation.core.panorama.registration`).

Prints markdown tables ready for docs/panorama.md (``--json FILE`` also writes the
figures). Nothing here is asserted; the tests check correctness, not speed. OpenCV runs
on one thread (``cv2.setNumThreads(1)``; the panorama's numba loops are serial): the
targets are per core.

Sections (``--sections cost,real,peer,tilt``; default all):

cost
    A simulated 100-s set (1,500 frames at 15 fps, ``--seed 5``) seeded by our filter on
    its IMU: ms per frame of ``IncrementalRegistration.step`` (registration and the canvas
    update; mean, median, p95, max) and seconds of ``global_adjustment`` over all 1,500
    frames. Targets: ≤ 10 ms per frame, ≤ 10 s for the adjustment.
real
    The real IMU sets 1–6 (``../shared/data/ese650``) with a camera rendered from their
    Vicon track (as ``bench_panorama``'s section real): per-frame orientation error after
    the best global rotation (RMS, degrees) and PSNR yaw-aligned and after the best
    global rotation, for the filter's orientations (datasheet + rest biases), ``stitch
    --register``, ``stitch --refine`` and Vicon. Target: ≤ 0.25° RMS refined.
peer
    OpenCV's feature stitcher, ``cv2.Stitcher`` in PANORAMA mode (ORB, all-pairs matching,
    ray bundle adjustment, wave correction, seam finding and multi-band blending), on every
    3rd frame of each set (5 fps; ``--peer-every``, ``--peer-frames``: the first 40 of
    those; stopped after ``--peer-timeout`` 300 s), against ours
    on the same frames (registration seeded by the filter, then the global adjustment).
    Both sets of camera rotations are stitched by our engine and scored the same way (its
    own output is a differently projected canvas); its time is its whole ``stitch()``.
    Target: ours sharper and ≥ 50× faster.

tilt
    What the yaw-aligned PSNR asks of the global tilt: real set 1's Vicon orientations
    tilted as a whole by 0–1° (a yaw shift cannot undo a tilt), and per set the global
    tilt between the filter's orientations and Vicon's, taken from the first frame (the
    gauge of ``--register`` and ``--refine``) and over all frames (the best global
    rotation).

Run: ``.venv/bin/python benchmarks/bench_registration.py [--quick]`` (``--quick``: 300
frames, sets 1–2, 20 peer frames). The machine is shared: the load is printed.
"""
from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_panorama import (  # noqa: E402
    CAM, CANVAS, DATA_ROOT, filter_orientations, frames_of, note, simulated_set, table,
)

from ukf_orientation.core import quaternion as quat  # noqa: E402
from ukf_orientation.core.data.datasets import load_imu, load_vicon  # noqa: E402
from ukf_orientation.core.panorama.image_metrics import best_rotation, compare_panorama  # noqa: E402
from ukf_orientation.core.panorama.projection import Panorama, body_optical_rotation  # noqa: E402
from ukf_orientation.core.panorama.registration import (  # noqa: E402
    IncrementalRegistration, Status, global_adjustment, rms_angle_after_alignment,
)

TARGET_MS, TARGET_ADJUST_S, TARGET_RMS_DEG, TARGET_SPEEDUP = 10.0, 10.0, 0.25, 50.0


def stitched(frames, qs) -> Panorama:
    pano = Panorama(CAM, *CANVAS)
    for f, q in zip(frames, qs):
        pano.add(f, q)
    return pano


def psnr_pair(frames, qs, texture) -> tuple[float, float]:
    """(yaw-aligned PSNR, PSNR after the best global rotation) of the frames stitched at
    ``qs``."""
    pano = stitched(frames, qs)
    mask = pano.weight > 0
    yaw = compare_panorama(pano.image, texture, mask, mask_source="weight > 0").psnr_aligned
    return float(yaw), float(best_rotation(pano.image, texture, mask).psnr)


def register(frames, q_seed, times: list | None = None):
    """``stitch --register``: the orientations used and the registration (its counts)."""
    pano = Panorama(CAM, *CANVAS)
    inc = IncrementalRegistration(pano)
    out = np.empty_like(q_seed)
    for k, (f, q) in enumerate(zip(frames, q_seed)):
        t = time.perf_counter()
        out[k] = inc.step(f, q).q
        if times is not None:
            times.append(time.perf_counter() - t)
    return out, inc


def counts_text(inc: IncrementalRegistration) -> str:
    c = inc.counts
    return (f"{c[Status.REFINED]} / {c[Status.REJECTED]} / {c[Status.IMU]}"
            + (f" ({inc.reseeded - inc.searched}"
               + (f" + {inc.searched} searched" if inc.searched else "") + ")"
               if inc.reseeded else ""))


# --------------------------------------------------------------------------- sections

def section_cost(quick: bool, results: dict) -> str:
    sim, _ = simulated_set(20.0 if quick else 100.0, seed=5)
    frames = frames_of(sim.cam)
    q_imu = quat.interpolate(sim.imu_ts, filter_orientations(sim.imu_ts, sim.counts), sim.cam_ts)
    register(frames[:5], q_imu[:5])                      # warm-up (numba, ORB, caches)
    times: list[float] = []
    q_reg, inc = register(frames, q_imu, times)
    ms = np.asarray(times[1:]) * 1e3                     # the first frame only adds
    t0 = time.perf_counter()
    g = global_adjustment(frames, q_reg, CAM)
    adjust_s = time.perf_counter() - t0
    truth = sim.cam_orientation
    rms = {label: rms_angle_after_alignment(q, truth)[0]
           for label, q in (("filter", q_imu), ("register", q_reg), ("refine", g.q))}
    results["cost"] = {
        "frames": len(frames), "mean_ms": float(ms.mean()), "median_ms": float(np.median(ms)),
        "p95_ms": float(np.percentile(ms, 95)), "max_ms": float(ms.max()),
        "adjust_s": adjust_s, "adjust_stages_s": g.seconds, "counts": dict(inc.counts),
        "reseeded": inc.reseeded, "rms_deg": rms}
    rows = [[len(frames), float(ms.mean()), float(np.median(ms)),
             float(np.percentile(ms, 95)), float(ms.max()), adjust_s,
             rms["filter"], rms["register"], rms["refine"], counts_text(inc)]]
    return table(["frames", "ms/frame mean", "median", "p95", "max",
                  f"adjustment of {len(frames)} frames (s)", "RMS filter °", "RMS register °",
                  "RMS refine °", "refined / rejected / IMU (image-motion seeds)"], rows)


@functools.lru_cache(maxsize=None)
def world_texture():
    """The one texture every real set's camera is rendered from (4096×2048, seed 0)."""
    from ukf_orientation.core.sim.texture import procedural_texture

    return procedural_texture(4096, 2048, seed=0)


@functools.lru_cache(maxsize=None)
def real_set(n: int):
    """Frames, stamps, filter and Vicon orientations at the frames of real set ``n``
    (rendered from :func:`world_texture`; once per run, shared by the sections); None
    when the set is missing."""
    from ukf_orientation.core.sim.simulate import camera_for_recording

    imu_path = DATA_ROOT / "imu" / f"imuRaw{n}.mat"
    vic_path = DATA_ROOT / "vicon" / f"viconRot{n}.mat"
    if not (imu_path.is_file() and vic_path.is_file()):
        return None
    ct, cam = camera_for_recording(vic_path, world_texture(), imu_path=imu_path, fps=15.0,
                                   seed=n)
    frames = frames_of(cam)
    del cam
    imu, vic = load_imu(imu_path), load_vicon(vic_path)
    ok = (ct >= imu.ts[0]) & (ct <= imu.ts[-1]) & (ct >= vic.ts[0]) & (ct <= vic.ts[-1])
    frames = [f for f, k in zip(frames, ok) if k]
    cts = ct[ok]
    q_f = quat.interpolate(imu.ts, filter_orientations(imu.ts, imu.counts), cts)
    q_v = quat.interpolate(vic.ts, vic.quats, cts)
    return frames, cts, q_f, q_v


def section_real(sets: list[int], texture, results: dict) -> str:
    rows = []
    for n in sets:
        t0 = time.perf_counter()
        data = real_set(n)
        if data is None:
            note(f"set {n}: missing under {DATA_ROOT}, skipped")
            continue
        frames, _, q_f, q_v = data
        times: list[float] = []
        q_reg, inc = register(frames, q_f, times)
        q_ref = global_adjustment(frames, q_reg, CAM).q
        row = {"frames": len(frames), "ms_per_frame": 1e3 * float(np.mean(times[1:])),
               "counts": dict(inc.counts), "reseeded": inc.reseeded}
        for label, q in (("filter", q_f), ("register", q_reg), ("refine", q_ref), ("Vicon", q_v)):
            yaw, rot = psnr_pair(frames, q, texture)
            row[label] = {"rms_deg": rms_angle_after_alignment(q, q_v)[0],
                          "psnr_yaw_aligned": yaw, "psnr_rot_aligned": rot}
        results.setdefault("real", {})[str(n)] = row
        rows.append([n, len(frames)]
                    + [row[k]["rms_deg"] for k in ("filter", "register", "refine")]
                    + [row[k]["psnr_yaw_aligned"] for k in ("filter", "refine", "Vicon")]
                    + [row[k]["psnr_rot_aligned"] for k in ("filter", "register", "refine", "Vicon")]
                    + [row["ms_per_frame"], counts_text(inc)])
        note(f"set {n}: {len(frames)} frames, {time.perf_counter() - t0:.1f} s")
    if rows:
        rows.append(["mean", sum(r[1] for r in rows)]
                    + [float(np.mean([r[k] for r in rows])) for k in range(2, 13)] + [""])
    return table(["set", "frames", "RMS filter °", "RMS register °", "RMS refine °",
                  "yaw-aligned PSNR filter", "refine", "Vicon",
                  "rot-aligned PSNR filter", "register", "refine", "Vicon",
                  "ms/frame register", "refined / rejected / IMU (image-motion seeds)"], rows)


def _opencv_stitch(frames, conn) -> None:
    """In a child process: ``cv2.Stitcher`` (PANORAMA) on RGB frames; sends ``(seconds,
    optical→world rotations of the frames it kept or None, their indices, status)``."""
    cv2.setNumThreads(1)
    bgr = [cv2.cvtColor(f, cv2.COLOR_RGB2BGR) for f in frames]
    st = cv2.Stitcher_create(cv2.Stitcher_PANORAMA)
    t0 = time.perf_counter()
    status, _ = st.stitch(bgr)
    seconds = time.perf_counter() - t0
    if status != cv2.Stitcher_OK:
        conn.send((seconds, None, np.empty(0, np.intp), int(status)))
        return
    kept = np.asarray(st.component(), np.intp).ravel()
    conn.send((seconds, np.array([c.R for c in st.cameras()], np.float64), kept, int(status)))


def opencv_stitcher(frames, timeout_s: float):
    """``cv2.Stitcher`` (PANORAMA) on RGB frames, in a child process stopped after
    ``timeout_s``: ``(seconds, body→world orientations of the frames it kept (or None),
    their indices, status)``; status ``"timeout"`` when stopped. Its cameras' ``R`` maps
    the optical frame to its world (checked: the transpose is off by tens of degrees)."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_opencv_stitch, args=(frames, send), daemon=True)
    t0 = time.perf_counter()
    proc.start()
    got = recv.poll(timeout_s)
    if not got:
        proc.kill()
        proc.join()
        return time.perf_counter() - t0, None, np.empty(0, np.intp), "timeout"
    seconds, r_wo, kept, status = recv.recv()
    proc.join()
    if r_wo is None:
        return seconds, None, kept, status
    q = quat.normalize(quat.from_matrix(r_wo @ body_optical_rotation(None).T))
    return seconds, q, kept, status


def section_peer(sets: list[int], texture, count: int, every: int, timeout_s: float,
                 results: dict) -> str:
    rows = []
    for n in sets:
        data = real_set(n)
        if data is None:
            continue
        frames, _, q_f, q_v = data
        pick = np.arange(0, len(frames), every)[:count]
        sub = [frames[i] for i in pick]
        t0 = time.perf_counter()
        q_reg, _ = register(sub, q_f[pick])
        q_ours = global_adjustment(sub, q_reg, CAM).q
        ours_s = time.perf_counter() - t0
        cv_s, q_cv, kept, status = opencv_stitcher(sub, timeout_s)
        row = {"frames": len(sub), "ours_s": ours_s, "opencv_s": cv_s, "opencv_status": status,
               "opencv_kept": int(kept.size)}
        row["ours_rms_deg"] = rms_angle_after_alignment(q_ours, q_v[pick])[0]
        row["ours_psnr_rot"] = psnr_pair(sub, q_ours, texture)[1]
        if q_cv is not None:
            kept_frames = [sub[i] for i in kept]
            row["opencv_rms_deg"] = rms_angle_after_alignment(q_cv, q_v[pick][kept])[0]
            row["opencv_psnr_rot"] = psnr_pair(kept_frames, q_cv, texture)[1]
            # Ours on only the frames OpenCV kept, for the same coverage.
            row["ours_psnr_rot_same_frames"] = psnr_pair(kept_frames, q_ours[kept], texture)[1]
        else:
            row.update(opencv_rms_deg=float("nan"), opencv_psnr_rot=float("nan"),
                       ours_psnr_rot_same_frames=float("nan"))
        results.setdefault("peer", {})[str(n)] = row
        stopped = status == "timeout"
        rows.append([n, len(sub), "stopped" if stopped else row["opencv_kept"],
                     row["ours_s"] * 1e3 / len(sub),
                     (f"> {cv_s * 1e3 / len(sub):.0f} (stopped after {timeout_s:g} s)"
                      if stopped else row["opencv_s"] * 1e3 / len(sub)),
                     (f"> {cv_s / ours_s:.0f}" if stopped else row["opencv_s"] / row["ours_s"]),
                     row["ours_rms_deg"], row["opencv_rms_deg"],
                     row["ours_psnr_rot_same_frames"], row["opencv_psnr_rot"]])
        note(f"peer set {n}: ours {ours_s:.1f} s, OpenCV {cv_s:.1f} s (status {status}, "
             f"{kept.size} of {len(sub)} frames kept)")
    done = [r for r in rows if not isinstance(r[4], str)]
    if done:
        rows.append(["mean (finished)", sum(r[1] for r in done), sum(r[2] for r in done)]
                    + [float(np.nanmean([r[k] for r in done])) for k in range(3, 10)])
    return table(["set", f"frames (every {every})", "kept by OpenCV", "ours ms/frame",
                  "OpenCV ms/frame", "speed-up", "RMS ours °", "RMS OpenCV °",
                  "rot-aligned PSNR ours", "OpenCV"], rows)


def tilt_deg(g) -> float:
    """The tilt of a world rotation: the angle it turns world z by (degrees)."""
    return float(np.degrees(np.arccos(np.clip(quat.to_matrix(g)[2, 2], -1.0, 1.0))))


def section_tilt(sets: list[int], texture, results: dict) -> str:
    from ukf_orientation.core.panorama.registration import best_global_rotation

    out = []
    data = real_set(sets[0])
    if data is not None:
        frames, _, _, q_v = data
        rows = []
        for deg in (0.0, 0.05, 0.1, 0.2, 0.5, 1.0):
            g = quat.from_rotvec(np.radians([deg, 0.0, 0.0]))
            yaw, rot = psnr_pair(frames, quat.multiply(g, q_v), texture)
            rows.append([deg, yaw, rot])
            results.setdefault("tilt_psnr", {})[str(deg)] = {"yaw_aligned": yaw, "rot_aligned": rot}
        out.append(f"Set {sets[0]}, Vicon orientations tilted as a whole:\n\n"
                   + table(["global tilt °", "yaw-aligned PSNR", "rot-aligned PSNR"], rows))
    rows = []
    for n in sets:
        data = real_set(n)
        if data is None:
            continue
        _, _, q_f, q_v = data
        first = tilt_deg(best_global_rotation(q_f[:1], q_v[:1]))
        every = tilt_deg(best_global_rotation(q_f, q_v))
        rows.append([n, first, every])
        results.setdefault("filter_tilt", {})[str(n)] = {"first_frame": first, "all_frames": every}
    if rows:
        rows.append(["mean"] + [float(np.mean([r[k] for r in rows])) for k in (1, 2)])
        out.append("The filter's global tilt against Vicon:\n\n"
                   + table(["set", "first frame °", "all frames (best global rotation) °"], rows))
    return "\n\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sections", default="cost,real,peer,tilt")
    ap.add_argument("--quick", action="store_true",
                    help="300 frames, real sets 1-2, 20 peer frames")
    ap.add_argument("--sets", default="1,2,3,4,5,6", help="real sets (default 1-6)")
    ap.add_argument("--peer-frames", type=int, default=40,
                    help="frames given to both in section peer (default 40)")
    ap.add_argument("--peer-every", type=int, default=3,
                    help="section peer takes every Kth frame (default 3: 5 fps)")
    ap.add_argument("--peer-timeout", type=float, default=300.0,
                    help="seconds after which cv2.Stitcher is stopped (default 300)")
    ap.add_argument("--json", type=Path, help="write the figures as JSON")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    sections = [s.strip() for s in args.sections.split(",") if s.strip()]
    sets = [1, 2] if args.quick else [int(s) for s in args.sets.split(",")]
    results: dict = {"cv2_threads": cv2.getNumThreads(), "load_avg_start": os.getloadavg()}
    out: list[str] = []

    def emit(text: str) -> None:
        out.append(text)
        print(text + "\n", flush=True)

    emit(f"Frames 320×240 (60° FOV) into {CANVAS[0]}×{CANVAS[1]}; OpenCV {cv2.__version__} "
         f"on {cv2.getNumThreads()} thread; load average at start {os.getloadavg()[0]:.2f} on "
         f"{os.cpu_count()} cores.")
    misses = []
    if "cost" in sections:
        emit("### cost per frame and of the global adjustment\n\n"
             + section_cost(args.quick, results))
        c = results["cost"]
        if c["mean_ms"] > TARGET_MS or c["p95_ms"] > TARGET_MS:
            misses.append(f"{c['mean_ms']:.2f} ms mean / {c['p95_ms']:.2f} ms p95 per frame "
                          f"(target {TARGET_MS:g})")
        if c["adjust_s"] > TARGET_ADJUST_S:
            misses.append(f"adjustment {c['adjust_s']:.1f} s (target {TARGET_ADJUST_S:g})")
    if {"real", "peer", "tilt"} & set(sections):
        texture = world_texture()
    if "real" in sections:
        emit("### real IMU sets, camera rendered from their Vicon\n\n"
             + section_real(sets, texture, results))
        worst = max((r["refine"]["rms_deg"] for r in results.get("real", {}).values()),
                    default=0.0)
        if worst > TARGET_RMS_DEG:
            misses.append(f"worst refined RMS {worst:.3f}° (target {TARGET_RMS_DEG:g}°)")
    if "peer" in sections:
        emit("### cv2.Stitcher (PANORAMA) on the same frames\n\n"
             + section_peer(sets, texture, 20 if args.quick else args.peer_frames,
                            args.peer_every, args.peer_timeout, results))
    if "tilt" in sections:
        emit("### global tilt and the yaw-aligned PSNR\n\n"
             + section_tilt(sets, texture, results))
    results["load_avg_end"] = os.getloadavg()
    emit("Missed: " + "; ".join(misses) + "." if misses else
         "Cost and RMS targets met in this run.")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2, default=float) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
