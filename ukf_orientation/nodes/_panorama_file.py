"""The stitcher's PNG: where it may be written and the writing (the package's output
policy, :mod:`ukf_orientation.core.outputs`; a file appears whole or not at all)."""
from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from ._common import NodeError

__all__ = ["output_path_problem", "write_panorama_png"]


def output_path_problem(value, overwrite: bool = False) -> str | None:
    """Why ``value`` cannot be the panorama's ``output_path`` (None: it can). Empty means
    "no file"; otherwise a ``.png`` path whose folder exists (never created here, as the
    command line's ``-o``: a typo must not make folders anywhere), that is not a symbolic
    link, and where no file stands that ukf_orientation did not write as a panorama unless
    ``overwrite`` (the package's output policy, :mod:`ukf_orientation.core.outputs`)."""
    from ..core.outputs import output_problem

    text = str(value)
    if not text:
        return None
    path = Path(text).expanduser()
    if path.suffix.lower() != ".png":
        return f"output_path {text!r}: the panorama is written as PNG; name it *.png"
    if path.is_dir():
        return f"output_path {text!r} is a folder; give a file name ending in .png"
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        return f"output_path {text!r}: folder {parent} does not exist"
    problem = output_problem(path, "panorama", "panorama", force=overwrite,
                             hint="set overwrite:=true to replace it")
    return f"output_path {problem}" if problem else None


def write_panorama_png(path: str | os.PathLike, image: np.ndarray,
                       overwrite: bool = False) -> Path:
    """Write the RGB ``image`` as the panorama PNG at ``path`` (checked again now: its
    folder may have gone, or another file appeared there since); the resolved path.
    NodeError with the reason when it cannot be written."""
    text = str(path)
    if not text:
        raise NodeError("output_path is empty: no file to write")
    problem = output_path_problem(text, overwrite)
    if problem:
        raise NodeError(problem)
    target = Path(text).expanduser()
    bgr = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGR)
    from ..core.atomic import atomic_write_bytes
    from ..core.outputs import OutputError, encode_png

    try:
        data = encode_png(bgr, "panorama")      # marked: the package's panorama
    except (cv2.error, OutputError) as exc:
        raise NodeError(f"{target}: OpenCV could not write the PNG "
                        f"({str(exc).strip().splitlines()[-1]})") from None
    atomic_write_bytes(target, data)            # a PNG appears whole or not at all
    return target.resolve()
