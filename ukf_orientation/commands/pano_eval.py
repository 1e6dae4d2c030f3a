"""``ukf-orientation pano-eval PANO.png TEXTURE.png``: a panorama against its texture.

Prints PSNR (dB, all channels), SSIM (Wang et al. 2004 on the grey images, Gaussian
window σ = 1.5) and the coverage over the covered area, as stitched and after the best
global yaw shift (heading is unobservable, so a panorama from estimated orientations may be
turned about the vertical as a whole), and that shift in columns and degrees. See
:mod:`ukf_orientation.core.panorama.image_metrics`.

The covered area is ``--mask FILE`` (non-zero = covered); by default ``PANO_mask.png``
next to the panorama when it exists (``stitch`` writes it: blending weight > 0), else the
pixels that are not pure black (``--no-mask`` forces that rule). The output says which.
The texture is resized to the panorama's size with ``cv2.INTER_AREA`` first.

Also after the best global **rotation** (3 degrees of freedom: features of both canvases,
a rotation RANSAC on their directions;
:func:`~ukf_orientation.core.panorama.image_metrics.best_rotation`),
which separates a panorama's sharpness from its global orientation. With
``--orientations FILE`` (``stamp,qx,qy,qz,qw``, e.g. ``stitch --refined-orientations``)
and ``--truth`` (a ``viconRotN.mat`` or another such CSV), the RMS angle between those
orientations and the truth (interpolated at their stamps) after the best global rotation
of the orientations.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from ._common import CommandError, add_force_arg, check_outputs, output

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "pano-eval", help="compare a panorama with the texture it shows",
        description="PSNR, SSIM (grey, sigma 1.5) and coverage of a panorama against the "
                    "source texture over the covered area, as stitched and after the best "
                    "global yaw shift (reported in degrees).")
    p.add_argument("panorama", metavar="PANO.png", type=Path, help="the panorama")
    p.add_argument("texture", metavar="TEXTURE.png", type=Path,
                   help="the equirectangular texture (e.g. DATA_ROOT/texture.png of a "
                        "simulated set); resized to the panorama with INTER_AREA")
    m = p.add_mutually_exclusive_group()
    m.add_argument("--mask", metavar="MASK.png", type=Path,
                   help="covered-area mask (non-zero = covered); default: PANO_mask.png "
                        "next to the panorama if it exists")
    m.add_argument("--no-mask", action="store_true",
                   help="ignore any mask file: pure-black pixels count as uncovered")
    p.add_argument("--orientations", metavar="FILE", type=Path,
                   help="per-frame orientations (stamp,qx,qy,qz,qw) to score against --truth")
    p.add_argument("--truth", metavar="FILE", type=Path,
                   help="ground truth for --orientations: viconRotN.mat or a stamp,qx,qy,qz,qw CSV")
    p.add_argument("--json", metavar="FILE", type=Path, help="write the figures as JSON")
    add_force_arg(p)
    return p


def _orientation_score(args):
    """RMS angle (deg) of --orientations against --truth after the best global rotation:
    a dict, or None without those options."""
    import numpy as np

    from ..core import quaternion as quat
    from ..core.data.datasets import DatasetError, load_vicon
    from ..core.panorama.registration import rms_angle_after_alignment
    from .stitch import read_orientation_csv

    if args.orientations is None and args.truth is None:
        return None
    if args.orientations is None or args.truth is None:
        raise CommandError("--orientations and --truth go together")
    ts, q = read_orientation_csv(args.orientations)
    if args.truth.suffix.lower() == ".mat":
        try:
            vic = load_vicon(args.truth)
        except DatasetError as exc:
            raise CommandError(str(exc)) from None
        tt, qt = vic.ts, vic.quats
    else:
        tt, qt = read_orientation_csv(args.truth)
    inside = (ts >= tt[0]) & (ts <= tt[-1])
    if inside.sum() < 2:
        raise CommandError(f"{args.truth}: its stamps ({tt[0]:.3f}-{tt[-1]:.3f} s) cover "
                           f"{int(inside.sum())} of the {ts.size} orientations")
    truth = quat.interpolate(tt, qt, ts[inside])
    rms, g, ang = rms_angle_after_alignment(q[inside], truth)
    return {"orientations": str(args.orientations), "truth": str(args.truth),
            "compared": int(inside.sum()), "rms_deg": rms, "max_deg": float(ang.max()),
            "median_deg": float(np.median(ang)), "global_rotation_q": [float(x) for x in g],
            "global_rotation_deg": float(np.degrees(quat.angle_between(g, quat.identity())))}


def _read(path: Path, what: str, grey: bool = False):
    import cv2

    path = Path(path)
    if not path.is_file():
        raise CommandError(f"{path}: no such {what} file")
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR)
    if img is None:
        raise CommandError(f"{path}: OpenCV cannot read this {what} image")
    return img if grey else cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def run(args: argparse.Namespace) -> int:
    from ..core.panorama.image_metrics import ImageMetricsError, best_rotation, compare_panorama
    from .stitch import mask_path

    default_mask = (mask_path(args.panorama) if args.mask is None and not args.no_mask
                    else None)
    check_outputs(args, [output(args.json, "JSON file", "metrics")],
                  reads=[args.panorama, args.texture, args.mask, default_mask,
                         args.orientations, args.truth])
    score = _orientation_score(args)
    pano = _read(args.panorama, "panorama")
    texture = _read(args.texture, "texture")
    mask = None
    source = "non-black pixels (no mask file)"
    mfile = args.mask
    if mfile is None and not args.no_mask and mask_path(args.panorama).is_file():
        mfile = mask_path(args.panorama)
    if args.no_mask:
        source = "non-black pixels (--no-mask)"
    if mfile is not None:
        mask = _read(mfile, "mask", grey=True) > 0
        if mask.shape != pano.shape[:2]:
            raise CommandError(f"{mfile}: mask is {mask.shape[1]}x{mask.shape[0]}, the "
                               f"panorama {pano.shape[1]}x{pano.shape[0]}")
        source = f"{mfile} (non-zero)"
    try:
        c = compare_panorama(pano, texture, mask, mask_source=source)
        rot = best_rotation(pano, texture, mask)
    except ImageMetricsError as exc:
        raise CommandError(f"{args.panorama}: {exc}") from None
    th, tw = texture.shape[:2]
    resized = f"resized {tw}x{th} -> {c.width}x{c.height} (INTER_AREA)" if (tw, th) != (
        c.width, c.height) else f"{tw}x{th}, same size"
    print(f"{args.panorama} vs {args.texture} ({resized})")
    print(f"covered area: {source}: {100.0 * c.coverage:.1f}% of the canvas")
    print(f"{'':12} {'PSNR dB':>8} {'SSIM':>7}")
    print(f"{'as stitched':12} {c.psnr:8.2f} {c.ssim:7.4f}")
    print(f"{'yaw-aligned':12} {c.psnr_aligned:8.2f} {c.ssim_aligned:7.4f}   shift "
          f"{c.shift_columns:+d} columns = {c.shift_deg:+.2f} deg (sub-pixel "
          f"{c.shift_subpixel_deg:+.3f} deg)")
    import math

    if math.isfinite(rot.angle_deg):
        print(f"{'rot-aligned':12} {rot.psnr:8.2f} {rot.ssim:7.4f}   rotation "
              f"{rot.angle_deg:.2f} deg (w, x, y, z) = "
              f"({', '.join(f'{x:+.5f}' for x in rot.q)}); {rot.inliers} of {rot.matches} "
              f"feature matches")
    else:                 # a textureless panorama or texture: nothing to align on
        print(f"{'rot-aligned':12} no features: {rot.matches} feature matches, "
              f"{rot.inliers} agreeing on one rotation (8 needed); no global rotation found")
    if score is not None:
        print(f"orientations {score['orientations']} vs {score['truth']}: {score['compared']} "
              f"of its orientations compared (those stamped within the truth's span; the "
              f"truth interpolated to them), after the best global rotation ({score['global_rotation_deg']:.2f} "
              f"deg) RMS {score['rms_deg']:.3f} deg, median {score['median_deg']:.3f}, "
              f"max {score['max_deg']:.3f}")
    if args.json is not None:
        out = c.as_dict()
        out["rotation_aligned"] = rot.as_dict()
        if score is not None:
            out["orientation_error"] = score
        out.update(written_by="ukf-orientation pano-eval",
                   panorama=str(args.panorama), texture=str(args.texture),
                   texture_size=[tw, th], ssim_on="grey (BT.601 luma)",
                   ssim_sigma=1.5)
        from ..core.atomic import atomic_open

        with atomic_open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
            fh.write("\n")
    return 0
