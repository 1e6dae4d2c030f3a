"""YAML loading that reads numbers the way users write them.

PyYAML implements YAML 1.1, whose float pattern needs a dot: ``1e-3`` and ``1e300`` load as
*strings*, so a calibration or parameters file written ``gyro_noise: 1e-3`` would be
refused ("got '1e-3'"). YAML 1.2 — and ROS 2's own parameter parser — read them as floats.
:func:`safe_load` is ``yaml.safe_load`` with the YAML 1.2 float pattern added (``1e-3``,
``-2E+5``, ``1e300``; the 1.1 forms keep working); nothing else changes (booleans, nulls,
quoted strings, integers stay what they were).
"""
from __future__ import annotations

import re
from typing import Any

import yaml

__all__ = ["safe_load"]

#: Decimal numbers with an exponent and no dot, which YAML 1.1 leaves as strings.
_EXP_FLOAT = re.compile(r"^[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+$")


class _Loader(yaml.SafeLoader):
    """SafeLoader that also resolves ``1e-3``-style scalars as floats."""


_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _EXP_FLOAT, list("-+0123456789"))


def safe_load(text: str) -> Any:
    """``yaml.safe_load(text)``, with ``1e-3``-style numbers read as floats."""
    return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass
