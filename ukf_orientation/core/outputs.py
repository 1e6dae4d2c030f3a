"""The output policy of every command and node, decided here once.

Before anything is computed, the files a command (or the stitcher node) is about to write
are checked together (:func:`check_outputs`); each refusal is one :class:`OutputError`
naming the file and what to do:

* an output is never a folder, and its folder must exist (nothing creates folders from a
  typo);
* an output is never replaced **through a link**: a symbolic link at the output's path is
  refused (``os.replace`` would put the file in the link's place, and the link's target
  would no longer be what the user linked);
* an output is never **another output of the same run** (``stitch --refined-orientations
  X.png -o X.png``; a derived output such as the coverage mask ``X_mask.png`` counts);
* an output is never **an input** of the same run: one of the files it reads (compared by
  the real path, so another spelling or a link to it is the same file), or a path inside
  a folder it reads that holds a recording (anything in a bag; in a data root ``imu/``,
  ``vicon/``, ``cam/``, ``truth/``, ``texture.png`` and any ``*.mat``);
* an existing file is replaced only when **the package wrote it, as the same kind of
  output** (:func:`written_as`: a PNG carrying the package's ``tEXt`` chunk for that kind,
  a CSV with the orientation header, a JSON with its ``written_by``, a calibration with its
  header), or when the user says so (``--force``; the stitcher's ``overwrite``).

PNGs the package writes carry a ``tEXt`` chunk ``ukf_orientation`` = kind
(:func:`encode_png`, :func:`png_text`); JSON documents a top-level ``written_by``.
"""
from __future__ import annotations

import json
import os
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from .errors import UkfOrientationError

__all__ = ["OutputError", "Output", "KINDS", "check_outputs", "output_problem",
           "written_as", "encode_png", "png_text", "mark_png", "WRITTEN_BY",
           "RECORDING_FOLDERS", "PNG_KEYWORD"]


class OutputError(UkfOrientationError):
    """An output that would destroy something: an input, another output, a file the
    package did not write, the target of a link."""


#: The kinds of file the package writes (what :func:`written_as` recognises).
KINDS = ("panorama", "coverage mask", "orientations", "metrics", "calibration", "plot",
         "magnetometer calibration")
#: Each kind as the messages say it ("not written by ukf_orientation as …").
KIND_PHRASES = {"panorama": "a panorama PNG", "coverage mask": "a coverage mask PNG",
                "orientations": "an orientation CSV", "metrics": "a metrics JSON",
                "calibration": "an IMU calibration YAML", "plot": "a plot PNG",
                "magnetometer calibration": "a magnetometer calibration YAML"}
#: The ``tEXt`` keyword of the package's PNGs; its text is the kind.
PNG_KEYWORD = "ukf_orientation"
#: ``written_by`` of the package's JSON documents starts with this.
WRITTEN_BY = "ukf-orientation"
#: What a data root holds that the commands read (relative to the root).
RECORDING_FOLDERS = ("imu", "vicon", "cam", "truth")

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_ORIENTATION_HEADER = "stamp,qx,qy,qz,qw"
_CALIBRATION_HEADER = "# ukf_orientation IMU calibration"
_MAG_CALIBRATION_HEADER = "# ukf_orientation magnetometer calibration"


@dataclass(frozen=True)
class Output:
    """One file a run writes: its path, what it is (for the messages, e.g. "panorama
    PNG") and its kind (:data:`KINDS`; None for a file that is never replaced, such as a
    bag, whose writer refuses an existing one itself)."""

    path: Path
    what: str
    kind: str | None


# ---- what the package wrote ---------------------------------------------------------------
def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(
        ">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def mark_png(png: bytes, kind: str) -> bytes:
    """``png`` (an encoded PNG) with the ``tEXt`` chunk ``ukf_orientation`` = ``kind``
    right after its header chunk."""
    if not png.startswith(_PNG_SIGNATURE) or png[12:16] != b"IHDR":
        raise ValueError("not a PNG")
    end = 8 + 12 + struct.unpack(">I", png[8:12])[0]
    text = _chunk(b"tEXt", PNG_KEYWORD.encode("latin-1") + b"\0" + kind.encode("latin-1"))
    return png[:end] + text + png[end:]


def encode_png(image, kind: str) -> bytes:
    """``image`` (BGR or grey, as OpenCV takes it) as PNG bytes marked as ``kind``."""
    import cv2

    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise OutputError("OpenCV could not encode the PNG")
    return mark_png(buf.tobytes(), kind)


def png_text(path: str | os.PathLike, limit: int = 1 << 20) -> dict[str, str]:
    """The ``tEXt`` chunks before the image data of the PNG at ``path`` (keyword → text;
    empty for anything that is not a readable PNG)."""
    out: dict[str, str] = {}
    try:
        with open(path, "rb") as fh:
            if fh.read(8) != _PNG_SIGNATURE:
                return out
            read = 8
            while read < limit:
                head = fh.read(8)
                if len(head) < 8:
                    break
                n, kind = struct.unpack(">I", head[:4])[0], head[4:]
                if kind in (b"IDAT", b"IEND"):
                    break
                data = fh.read(n)
                fh.read(4)
                read += 12 + n
                if kind == b"tEXt" and b"\0" in data:
                    key, _, text = data.partition(b"\0")
                    out[key.decode("latin-1")] = text.decode("latin-1")
    except OSError:
        return {}
    return out


def _first_line(path: Path) -> str:
    try:
        with open(path, "rb") as fh:
            return fh.readline(256).decode("utf-8", "replace").strip()
    except OSError:
        return ""


def written_as(path: str | os.PathLike, kind: str) -> bool:
    """Whether the file at ``path`` is one the package writes as ``kind``."""
    path = Path(path)
    if not path.is_file():
        return False
    if kind in ("panorama", "coverage mask", "plot"):
        return png_text(path).get(PNG_KEYWORD) == kind
    if kind == "orientations":
        return _first_line(path).replace(" ", "") == _ORIENTATION_HEADER
    if kind == "calibration":
        return _first_line(path).startswith(_CALIBRATION_HEADER)
    if kind == "magnetometer calibration":
        return _first_line(path).startswith(_MAG_CALIBRATION_HEADER)
    if kind == "metrics":
        try:
            if path.stat().st_size > 64 << 20:
                return False
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return False
        return isinstance(doc, dict) and str(doc.get("written_by", "")).startswith(WRITTEN_BY)
    return False


# ---- the checks ---------------------------------------------------------------------------
def output_problem(path: str | os.PathLike, what: str, kind: str | None, *,
                   force: bool = False, hint: str = "pass --force to replace it") -> str | None:
    """Why ``path`` cannot be written as this output on its own (None: it can): a folder,
    a missing folder, a link, or an existing file the package did not write as ``kind``
    (unless ``force``). ``hint``: how the user says "replace it" (the command's option,
    the node's parameter)."""
    path = Path(path)
    if path.is_dir():
        return f"{path}: is a directory, expected a path for the {what}"
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        return f"{path}: cannot write the {what}: folder {parent} does not exist"
    if path.is_symlink():
        return (f"{path}: is a symbolic link (to {os.readlink(path)}); an output never "
                f"replaces a file through a link: give the file's own path or another name")
    if kind is not None and path.exists() and not force and not written_as(path, kind):
        return (f"{path}: exists and was not written by ukf_orientation as "
                f"{KIND_PHRASES.get(kind, kind)}; "
                f"{hint}, or write the {what} elsewhere")
    return None


def check_outputs(outputs: Iterable[Output | None], *, reads: Iterable = (),
                  force: bool = False, hint: str = "pass --force to replace it") -> None:
    """Raise :class:`OutputError` for the first output that breaks the policy (see the
    module docstring); ``None`` entries (options not given) are skipped. ``reads``: the
    run's input files and folders (None entries skipped)."""
    outs = [o for o in outputs if o is not None and o.path is not None]
    inputs = [Path(r) for r in reads if r is not None]
    seen: dict[Path, Output] = {}
    for o in outs:
        problem = output_problem(o.path, o.what, None)
        if problem:
            raise OutputError(problem)
        real = Path(os.path.realpath(o.path))
        other = seen.get(real)
        if other is not None:
            raise OutputError(f"{o.path}: is also the {other.what} of this command; give the "
                              f"{o.what} another name")
        seen[real] = o
        refuse_inputs(Path(o.path), o.what, inputs)
    for o in outs:
        problem = output_problem(o.path, o.what, o.kind, force=force, hint=hint)
        if problem:
            raise OutputError(problem)


def refuse_inputs(path: Path, what: str, reads: Iterable[Path]) -> None:
    """Raise :class:`OutputError` when writing ``path`` would replace or pose as an input
    (see the module docstring)."""
    out = Path(os.path.abspath(path))
    out_real = Path(os.path.realpath(path))
    for r in reads:
        r = Path(r)
        if r.is_file():
            same = out_real == Path(os.path.realpath(r)) or (
                path.exists() and os.path.samefile(path, r))
            if same:
                raise OutputError(f"{path}: is an input of this command; write the {what} "
                                  f"under another name")
        elif r.is_dir():
            root = Path(os.path.realpath(r))
            if out_real != root and root not in out_real.parents:
                continue
            rel = out_real.relative_to(root)
            if (root / "metadata.yaml").is_file():
                raise OutputError(f"{path}: is inside the bag {r}, an input of this "
                                  f"command; write the {what} elsewhere")
            if (rel.parts[:1] and rel.parts[0] in RECORDING_FOLDERS) or rel == Path(
                    "texture.png") or out.suffix.lower() == ".mat":
                raise OutputError(f"{path}: would overwrite or pose as a recording in the "
                                  f"data root {r}; write the {what} elsewhere")
