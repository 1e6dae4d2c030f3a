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
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from ._common import CommandError, check_output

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
    p.add_argument("--json", metavar="FILE", type=Path, help="write the figures as JSON")
    return p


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
    from ..core.panorama.image_metrics import ImageMetricsError, compare_panorama
    from .stitch import mask_path

    check_output(args.json, "JSON file",
                 reads=[args.panorama, args.texture, getattr(args, "mask", None)])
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
    if args.json is not None:
        out = c.as_dict()
        out.update(panorama=str(args.panorama), texture=str(args.texture),
                   texture_size=[tw, th], ssim_on="grey (BT.601 luma)",
                   ssim_sigma=1.5)
        from ..core.atomic import atomic_open

        with atomic_open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
            fh.write("\n")
    return 0
