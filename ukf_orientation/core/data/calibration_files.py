"""Which IMU calibration a name means, for the command line's ``--calibration`` and the
nodes' ``calibration_file`` alike: ``datasheet`` (no file: the datasheet scales with the
biases measured over the recording's rest period), a calibration YAML, or a bare file name
of the package's ``config`` folders — a board's calibration, such as
``ese650_calibration.yaml``, which the ``ese650`` sensor profile names
(:func:`~ukf_orientation.core.filter.profiles.profile_calibration`)."""
from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

from ..config_dirs import config_dirs
from .calibration import Calibration, CalibrationError

__all__ = ["DATASHEET", "find_calibration", "load_named_calibration"]

#: The name that asks for the datasheet scales (no calibration file).
DATASHEET = "datasheet"


def find_calibration(name: str | os.PathLike | None) -> Path | None:
    """The calibration file ``name`` means, or None for the datasheet (``None``, ``""``
    or ``"datasheet"``): the file itself when it exists (a path as given, relative to the
    working directory), else a bare file name found in the package's ``config`` folders
    (:func:`~ukf_orientation.core.config_dirs.config_dirs`). Raises
    :class:`CalibrationError` (one line) when there is no such file."""
    if name is None:
        return None
    text = os.fspath(name)
    if text in ("", DATASHEET):
        return None
    path = Path(text).expanduser()
    if path.is_file():
        return path
    where = ""
    if os.sep not in text and (os.altsep is None or os.altsep not in text):
        dirs = config_dirs()
        for d in dirs:
            if (d / text).is_file():
                return d / text
        where = f" (nor in the package's config folders: {', '.join(map(str, dirs))})"
    raise CalibrationError(f"{text}: no such calibration file{where}; "
                           f"'{DATASHEET}' asks for the datasheet scales")


def load_named_calibration(name: str | os.PathLike | None) -> Calibration | None:
    """:func:`find_calibration`, loaded (None: the datasheet). A file found in the
    package's ``config`` folders says so in its ``source`` (``factory (sets 1, 2, 3, 4,
    5, 6) from the package's ese650_calibration.yaml``)."""
    path = find_calibration(name)
    if path is None:
        return None
    cal = Calibration.load(path)
    if not Path(os.fspath(name)).expanduser().is_file():          # found in config/
        cal = replace(cal, source=f"{cal.source} from the package's {path.name}")
    return cal
