"""``ukf-orientation stitch DATA_ROOT --set N -o pano.png``: an offline panorama of one set.

Stitches the set's camera frames (``cam/camN.mat``) into an equirectangular panorama
(:class:`~ukf_orientation.core.panorama.projection.Panorama`) with the orientation at each frame
stamp interpolated by slerp from

* ``--orientation est.csv``: an estimate file, header ``stamp,qx,qy,qz,qw`` (body→world,
  ROS order x, y, z, w), as ``ukf-orientation estimate`` and ``run`` write it;
* ``--vicon``: the set's Vicon ground truth (``vicon/viconRotN.mat``);
* neither: the filter, run here on the set's IMU recording as ``estimate`` runs it
  (``--calibration``, ``--rest-bias``, ``--profile``, ``--params`` as there: by default
  the ``ese650`` profile and the board calibration it names).

Frames stamped outside the orientations' time span are skipped and counted. Writes the
panorama PNG and, next to it, ``<name>_mask.png``: 255 where the canvas is covered
(blending weight > 0), 0 elsewhere, which ``pano-eval`` picks up.

Image registration (:mod:`ukf_orientation.core.panorama.registration`):

* ``--register``: each frame is aligned to the panorama composed so far, seeded by the
  orientation above with the correction of the last registered frame carried forward;
  a correction is used only when the registration is confident, else the seed;
* ``--refine``: ``--register``, then a rotation-only bundle adjustment over all frames
  (pairwise matches of overlapping frames, loop closure), and the panorama is stitched
  again with the adjusted orientations;
* ``--refined-orientations FILE``: the per-frame orientations used, one row per stitched
  frame (``stamp,qx,qy,qz,qw``, ROS order).

The summary says how many frames were refined, rejected or left to the IMU.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from ._common import (
    CommandError, add_filter_args, add_force_arg, add_smooth_arg, calibration_for,
    calibration_path,
    check_outputs, chosen_calibration, load_params, output, profile_file, profile_for,
    run_filter,
)

from ._orientation_csv import CSV_HEADER, read_orientation_csv  # noqa: F401 (re-exported)

__all__ = ["add_parser", "run", "read_orientation_csv", "write_orientation_csv", "mask_path",
           "canvas_size"]


def canvas_size(text: str) -> tuple[int, int]:
    """argparse type of ``--canvas``: ``"1920x960"`` → ``(1920, 960)``."""
    parts = text.lower().split("x")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 1920x960, got {text!r}") from None
    if not (8 <= w <= 16384 and 4 <= h <= 8192):
        raise argparse.ArgumentTypeError(
            f"canvas must be 8..16384 x 4..8192 pixels, got {w}x{h}")
    return w, h


def positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {n}")
    return n


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "stitch", help="stitch a set's camera frames into a panorama",
        description="Stitch cam/camN.mat into an equirectangular panorama, with the "
                    "orientation at each frame stamp (slerp) from an estimate CSV, from "
                    "Vicon, or (neither) from the filter run on the set's IMU.")
    p.add_argument("data_root", metavar="DATA_ROOT", type=Path,
                   help="folder with cam/camN.mat (and imu/, vicon/)")
    p.add_argument("--set", type=int, required=True, metavar="N", help="set number")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--orientation", metavar="est.csv", type=Path,
                     help="orientations as CSV (stamp,qx,qy,qz,qw; body->world, ROS order)")
    src.add_argument("--vicon", action="store_true",
                     help="use the set's Vicon ground truth")
    p.add_argument("--every", type=positive_int, default=1, metavar="K",
                   help="stitch every Kth camera frame (default 1: all)")
    p.add_argument("--canvas", type=canvas_size, default=(1920, 960), metavar="WxH",
                   help="panorama size (default 1920x960; 2:1 gives square pixels)")
    p.add_argument("--fov", type=float, default=60.0, metavar="DEG",
                   help="horizontal field of view of the pinhole camera (default 60, as "
                        "the simulator and the stitcher node)")
    p.add_argument("--no-feather", dest="feather", action="store_false",
                   help="plain mean of the frames instead of the centre-weighted blend")
    p.add_argument("--register", action="store_true",
                   help="align each frame to the panorama composed so far (seeded by the "
                        "orientations, correction carried forward; used only when confident)")
    p.add_argument("--refine", action="store_true",
                   help="--register, then a rotation-only bundle adjustment over all frames "
                        "(loop closure), and stitch again")
    p.add_argument("--refined-orientations", metavar="FILE", type=Path,
                   help="write the orientation used for each stitched frame as CSV "
                        "(stamp,qx,qy,qz,qw)")
    add_filter_args(p)
    add_smooth_arg(p)
    p.add_argument("-o", "--output", metavar="pano.png", type=Path, required=True,
                   help="panorama PNG to write (the mask goes next to it as *_mask.png)")
    add_force_arg(p)
    return p


def mask_path(pano: Path) -> Path:
    """``dir/name.png`` → ``dir/name_mask.png``."""
    pano = Path(pano)
    return pano.with_name(pano.stem + "_mask" + (pano.suffix or ".png"))


def _orientations(args, dataset):
    """``(ts, q_wxyz, description)`` of the orientation source."""
    if args.smooth and (args.orientation is not None or args.vicon):
        raise CommandError("--smooth applies when stitch runs the filter; with "
                           "--orientation or --vicon drop it")
    if args.orientation is not None:
        ts, q = read_orientation_csv(args.orientation)
        return ts, q, f"{args.orientation}"
    if args.vicon:
        if not dataset.has_vicon:
            raise CommandError(f"{dataset.vicon_path}: no such file (set {dataset.number} "
                               f"has no Vicon ground truth)")
        vic = dataset.vicon()
        return vic.ts, vic.quats, f"Vicon ({dataset.vicon_path.name})"
    if not dataset.imu_path.is_file():
        raise CommandError(f"{dataset.imu_path}: no such file (needed to run the filter; "
                           f"or give --orientation or --vicon)")
    profile = profile_for(args, mat=True)
    params = load_params(args.params, profile)
    cal_file = chosen_calibration(args, profile)
    imu = dataset.imu()
    cal = calibration_for(imu, cal_file, args.rest_bias)
    q = run_filter(imu, cal, params, smooth=args.smooth)
    how = "the smoothed filter" if args.smooth else "the filter"
    return imu.ts, q, f"{how} on {dataset.imu_path.name} (calibration: {cal.source})"


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..core import quaternion as quat
    from ..core.data.datasets import DataSet
    from ..core.panorama.projection import Panorama, PinholeCamera, ProjectionError

    if not (1.0 <= args.fov <= 170.0):      # also NaN; before any file is read
        raise CommandError(f"--fov must be in [1, 170] degrees, got {args.fov:g}")
    if args.output.suffix.lower() != ".png":
        raise CommandError(f"{args.output}: the panorama is written as PNG; name it *.png")
    # Every file this run writes, the derived mask too, against each other and the inputs.
    check_outputs(args, [output(args.output, "panorama PNG", "panorama"),
                         output(mask_path(args.output), "coverage mask", "coverage mask"),
                         output(args.refined_orientations, "orientation CSV", "orientations")],
                  reads=[args.data_root, args.orientation, args.params,
                         profile_file(args, mat=True),
                         args.calibration if args.orientation is not None or args.vicon
                         else calibration_path(args, profile_for(args, mat=True))])
    if not args.data_root.is_dir():
        raise CommandError(f"{args.data_root}: no such data directory")
    dataset = DataSet(args.data_root, args.set)
    if not dataset.has_camera:
        raise CommandError(f"{dataset.cam_path}: no such file (set {args.set} has no camera "
                           f"recording; `ukf-orientation simulate --camera-only` renders one)")
    cam = dataset.camera()
    ts, q, source = _orientations(args, dataset)
    n = len(cam)
    picked = np.arange(0, n, args.every)
    stamps = cam.ts[picked]
    inside = (stamps >= ts[0]) & (stamps <= ts[-1])
    if not inside.any():
        raise CommandError(
            f"{args.orientation if args.orientation is not None else source}: the orientations "
            f"({ts[0]:.3f}–{ts[-1]:.3f} s) cover none of the {n} camera frames "
            f"({cam.ts[0]:.3f}–{cam.ts[-1]:.3f} s)")
    use = picked[inside]
    q_frames = quat.interpolate(ts, q, cam.ts[use])
    height, width = cam.frames.shape[1:3]
    check_memory(args.canvas, refine=args.refine)
    try:
        camera = PinholeCamera.from_fov(width, height, args.fov)
        pano = Panorama(camera, *args.canvas, feather=args.feather)
    except ProjectionError as exc:
        raise CommandError(str(exc)) from None
    q_frames, elapsed, report = _compose(args, cam, use, q_frames, camera, pano)
    mpath = _write_panorama(args.output, pano)
    if args.refined_orientations is not None:
        write_orientation_csv(args.refined_orientations, cam.ts[use], q_frames)
    skipped_every = n - picked.size
    outside = int((~inside).sum())
    print(f"{args.output}: {width}x{height} frames -> {pano.width}x{pano.height} panorama, "
          f"{use.size} of {n} frames stitched"
          + (f" (--every {args.every}: {skipped_every} left out)" if args.every > 1 else "")
          + (f", {outside} outside the orientations' time span skipped" if outside else "")
          + f"; orientations from {source}; {100.0 * pano.coverage:.1f}% covered; "
          f"{1e3 * elapsed / use.size:.2f} ms per frame; mask {mpath}" + report
          + (f"; orientations used: {args.refined_orientations}"
             if args.refined_orientations is not None else ""))
    return 0


#: Bytes one canvas pixel takes at the peak: the panorama's sums, weight and image (19) and
#: writing the PNG and its mask (the address space grew by 4.22 - 0.54 GB = 27.5 bytes a
#: pixel stitching --canvas 16384x8192 --refine, that fixed part included).
PANORAMA_BYTES_PER_PIXEL = 26
#: What a stitch takes besides the canvas (the registration's views and kernels, the
#: adjustment's matches, the encoder's tables: 0.33 GB of the figure above).
OVERHEAD_BYTES = 384 << 20


def check_memory(canvas: tuple[int, int], *, refine: bool = False) -> None:
    """Refuse, with the figures, a canvas this process has no memory for (it ended in an
    ``_ArrayMemoryError`` traceback: ``--canvas 16384x8192 --refine`` under a 4 GB limit),
    before the panorama is allocated. Nothing is refused where the limits cannot be read."""
    import math

    from ..core.memory import available, gigabytes

    w, h = canvas
    need = w * h * PANORAMA_BYTES_PER_PIXEL + OVERHEAD_BYTES
    have = available()
    if have is None or need <= have.bytes:
        return
    fit = max(0, have.bytes - OVERHEAD_BYTES) / PANORAMA_BYTES_PER_PIXEL
    side = int(math.sqrt(fit / 2.0)) // 64 * 64       # a 2:1 canvas that would fit
    hint = (f"; a 2:1 canvas up to about {2 * side}x{side} fits" if side >= 64 else "")
    raise CommandError(
        f"--canvas {w}x{h}{' with --refine' if refine else ''} needs about "
        f"{gigabytes(need)} ({PANORAMA_BYTES_PER_PIXEL} bytes a canvas pixel for the "
        f"panorama and its PNG), and this process has {gigabytes(have.bytes)} left "
        f"({have.limit}){hint}")


def _compose(args, cam, use, q_frames, camera, pano):
    """The frames ``use`` into ``pano`` at ``q_frames`` (registered to the panorama and,
    with ``--refine``, adjusted as a whole): the orientations used, the seconds taken by
    the composition (without the adjustment) and what the registration did, as text."""
    import numpy as np

    t0 = time.perf_counter()
    if not (args.register or args.refine):
        for i, qi in zip(use, q_frames):
            pano.add(np.ascontiguousarray(cam.frames[i]), qi)
        return q_frames, time.perf_counter() - t0, ""
    from ..core.panorama.registration import IncrementalRegistration, Status

    inc = IncrementalRegistration(pano)
    q_used = np.empty_like(q_frames)
    for k, (i, qi) in enumerate(zip(use, q_frames)):
        q_used[k] = inc.step(np.ascontiguousarray(cam.frames[i]), qi).q
    elapsed = time.perf_counter() - t0
    c = inc.counts
    report = (f"; registration: {c[Status.REFINED]} frames refined, {c[Status.REJECTED]} "
              f"rejected, {c[Status.IMU]} left to the IMU"
              + (f" ({inc.reseeded} of the refined seeded again where the IMU's was "
                 f"rejected: {inc.reseeded - inc.searched} by the image motion, "
                 f"{inc.searched} found around the IMU's seed)" if inc.reseeded else ""))
    if args.refine:
        q_used, text = _refine(cam, use, q_used, camera, pano)
        report += text
    return q_used, elapsed, report


def _write_panorama(output: Path, pano) -> Path:
    """The panorama PNG and its coverage mask beside it, each written atomically and
    marked as the package's (:func:`~ukf_orientation.core.outputs.encode_png`); the mask's
    path."""
    import cv2
    import numpy as np

    from ..core.atomic import atomic_write_bytes
    from ..core.outputs import encode_png

    bgr = cv2.cvtColor(np.ascontiguousarray(pano.image), cv2.COLOR_RGB2BGR)
    mask = np.zeros(pano.weight.shape, np.uint8)     # 2 bytes a pixel (np.where took 9)
    mask[pano.weight > 0] = 255
    mpath = mask_path(output)
    for path, img, kind in ((output, bgr, "panorama"), (mpath, mask, "coverage mask")):
        atomic_write_bytes(path, encode_png(img, kind))
    return mpath


def write_orientation_csv(path: Path, stamps, q_wxyz) -> None:
    """``stamp,qx,qy,qz,qw`` rows (body→world, ROS order), written atomically."""
    import numpy as np

    from ..core import quaternion as quat
    from ..core.atomic import atomic_open

    rows = np.column_stack([np.asarray(stamps, float), quat.to_xyzw(np.asarray(q_wxyz, float))])
    with atomic_open(path, "w") as fh:
        fh.write(CSV_HEADER + "\n")
        np.savetxt(fh, rows, fmt=["%.9f", "%.9f", "%.9f", "%.9f", "%.9f"], delimiter=",")


def _refine(cam, use, q_used, camera, pano):
    """The global adjustment of ``--refine``: adjusts ``q_used``, stitches ``pano`` again
    (reset) with the result; returns the adjusted orientations and the summary's part."""
    import time

    import numpy as np

    from ..core.panorama.registration import global_adjustment

    t0 = time.perf_counter()
    frames = [np.ascontiguousarray(cam.frames[i]) for i in use]
    g = global_adjustment(frames, q_used, camera)
    seconds = time.perf_counter() - t0
    pano.reset()
    for f, qi in zip(frames, g.q):
        pano.add(f, qi)
    import math

    residual = (f"ray residual {g.rms_before_deg:.3f} -> {g.rms_after_deg:.3f} deg RMS"
                if math.isfinite(g.rms_before_deg) and math.isfinite(g.rms_after_deg)
                else "ray residual: no features (no frame pair matched; the orientations "
                     "kept as registered)")
    return g.q, (f"; global adjustment: {g.pairs_used} of {g.pairs_tried} frame pairs, "
                 f"{g.correspondences} correspondences, {g.iterations} iterations, "
                 f"{residual}, {g.unconstrained} frames without matches, {seconds:.2f} s")
