"""The package's ``config`` folders, wherever the package is installed: where sensor
profiles (``config/ese650.yaml``), the boards' calibrations
(``config/ese650_calibration.yaml``) and the DDS profile (``config/fastdds.xml``) are
found by name."""
from __future__ import annotations

import os
import sys
from pathlib import Path

__all__ = ["config_dirs"]

_PACKAGE = "ukf_orientation"


def config_dirs() -> list[Path]:
    """Folders searched for a file of the package's ``config``, in order: the source
    checkout or editable install, a pip install's ``share/ukf_orientation/config``, each
    colcon install's share folder on ``AMENT_PREFIX_PATH``."""
    dirs = [Path(__file__).resolve().parents[2] / "config"]            # source / editable
    dirs.append(Path(sys.prefix) / "share" / _PACKAGE / "config")       # pip install
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / "share" / _PACKAGE / "config")   # colcon install
    seen, out = set(), []
    for d in dirs:
        if d not in seen:
            seen.add(d)
            out.append(d)
    return out
