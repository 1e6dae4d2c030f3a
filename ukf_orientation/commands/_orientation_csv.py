"""Reading a ``stamp,qx,qy,qz,qw`` orientation CSV (``estimate``, ``run``, ``stitch
--refined-orientations`` write it) — one reader for every command that takes one
(``stitch --orientation``, ``pano-eval --orientations / --truth``, ``evaluate BAG
--estimate``), so that a file one refuses no other takes: a header without rows, a
non-numeric or non-finite value, a zero quaternion each end in one line naming the file
and the row, never a numpy warning or a table of ``nan``."""
from __future__ import annotations

from pathlib import Path

from ._common import CommandError

__all__ = ["CSV_HEADER", "COV_HEADER", "read_orientation_csv"]

CSV_HEADER = "stamp,qx,qy,qz,qw"
#: ``estimate --covariance``'s header: nine covariance columns after the quaternion (read
#: here as the five-column file: the covariances are not used)
COV_HEADER = CSV_HEADER + "," + ",".join(f"cov_{r}{c}" for r in "xyz" for c in "xyz")


def read_orientation_csv(path: Path, *, increasing: bool = True):
    """``(ts, q_wxyz)`` from a ``stamp,qx,qy,qz,qw`` file; :class:`CommandError` naming
    the file and the problem otherwise. ``increasing``: the stamps must increase strictly
    (to interpolate); False accepts any order (an estimate whose filter started over, or
    rejected samples that repeat a stamp: ``evaluate`` scores it part by part)."""
    import numpy as np

    from ..core import quaternion as quat

    path = Path(path)
    if not path.is_file():
        raise CommandError(f"{path}: no such orientation file")
    try:
        with open(path, encoding="utf-8") as fh:
            header = fh.readline().strip()
            body = fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise CommandError(f"{path}: cannot read the orientation file ({exc})") from None
    header = header.replace(" ", "")
    width = 14 if header == COV_HEADER else 5
    if header not in (CSV_HEADER, COV_HEADER):
        raise CommandError(
            f"{path}: expected the header '{CSV_HEADER}' (as `ukf-orientation estimate` "
            f"writes), got {header[:60]!r}")
    if not body.strip():
        raise CommandError(f"{path}: holds no orientations (only the header)")
    try:
        rows = np.loadtxt(body.splitlines(), delimiter=",", ndmin=2)
    except ValueError as exc:
        raise CommandError(f"{path}: not a numeric CSV ({str(exc).splitlines()[0]})") from None
    if rows.shape[1] != width:
        raise CommandError(f"{path}: expected rows of {width} numbers ({header}), got "
                           f"{rows.shape[0]} rows of {rows.shape[1]}")
    rows = rows[:, :5]
    if rows.shape[0] < 2:
        raise CommandError(f"{path}: need at least 2 orientations to interpolate, got "
                           f"{rows.shape[0]}")
    if not np.isfinite(rows).all():
        i = int(np.argmax(~np.isfinite(rows).all(axis=1)))
        raise CommandError(f"{path}: non-finite value in data row {i + 1}")
    ts = rows[:, 0]
    if increasing:
        d = np.diff(ts)
        if (d <= 0).any():
            i = int(np.argmax(d <= 0))
            raise CommandError(f"{path}: stamps must increase strictly; data row {i + 2} "
                               f"({ts[i + 1]:.6f}) follows {ts[i]:.6f}")
    norm = np.linalg.norm(rows[:, 1:], axis=1)
    if (norm < 1e-6).any():
        i = int(np.argmax(norm < 1e-6))
        bad = int((norm < 1e-6).sum())
        raise CommandError(f"{path}: zero quaternion in data row {i + 1}"
                           + (f" ({bad} of the {len(norm)} rows)" if bad > 1 else "")
                           + ": not an orientation")
    return ts, quat.normalize(quat.from_xyzw(rows[:, 1:]))
