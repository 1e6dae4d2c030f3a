"""Type and range checks of a ROS 2 parameters file's values against a node's parameter
table, without rclpy: the one-line error names the file, the node's section, the key and
what was expected (rcl's own refusal names neither the file nor the range, and a value
outside a range is refused only when the node declares it).

A table is the nodes' own (``name → (default, description, (lo, hi) or None[, ...])``):
the default's type is the type rcl declares, so a value must have it exactly, as rcl
requires (a ``1`` for a floating-point parameter is refused by rcl: ``1.0``).
"""
from __future__ import annotations

import math
import os
from typing import Any, Mapping

from .errors import UkfOrientationError

__all__ = ["ParameterFileError", "value_problem", "check_section"]


class ParameterFileError(UkfOrientationError):
    """A parameters file holds a value its node would refuse."""


def _kind(default: Any) -> str:
    if isinstance(default, bool):
        return "true or false"
    if isinstance(default, int):
        return "a whole number"
    if isinstance(default, float):
        return "a floating-point number (with a decimal point, e.g. 1.0)"
    if isinstance(default, str):
        return "a string"
    if isinstance(default, (list, tuple)):
        inner = default[0] if default else 0.0
        return "a list of " + ("floating-point numbers (e.g. [1.0, 2.0])"
                               if isinstance(inner, float) else "values")
    return type(default).__name__


def _is(value: Any, default: Any) -> bool:
    if isinstance(default, bool):
        return isinstance(value, bool)
    if isinstance(default, int):
        return isinstance(value, int) and not isinstance(value, bool)
    if isinstance(default, float):
        return isinstance(value, float)
    if isinstance(default, str):
        return isinstance(value, str)
    if isinstance(default, (list, tuple)):
        if not isinstance(value, list):
            return False
        inner = default[0] if default else None
        return inner is None or all(_is(v, inner) for v in value)
    return True


def value_problem(value: Any, default: Any, rng: tuple | None = None) -> str | None:
    """What a value must be for a parameter with this ``default`` (its type) and range
    ``rng`` (``(lo, hi)``, inclusive; None: any), when ``value`` is not that; else None."""
    if not _is(value, default):
        expected = _kind(default)
        if rng is not None:
            expected += f" in [{rng[0]:g}, {rng[1]:g}]"
        return expected
    if rng is not None and not (rng[0] <= value <= rng[1]):
        return f"{_kind(default)} in [{rng[0]:g}, {rng[1]:g}]"
    if isinstance(value, float) and not math.isfinite(value) and rng is not None:
        return f"a finite number in [{rng[0]:g}, {rng[1]:g}]"
    return None


def check_section(path: str | os.PathLike, node: str, params: Mapping[str, Any],
                  table: Mapping[str, tuple]) -> None:
    """Raise :class:`ParameterFileError` for the first parameter of ``params`` (the
    ``ros__parameters`` of section ``node`` in the file at ``path``) that ``table`` knows
    and whose value the node would refuse; parameters the table does not know are left
    alone (the node warns about them)."""
    for key, value in params.items():
        entry = table.get(key)
        if entry is None:
            continue
        default, rng = entry[0], entry[2] if len(entry) > 2 else None
        expected = value_problem(value, default, rng)
        if expected is not None:
            raise ParameterFileError(f"{path}: {node}: parameter '{key}' must be {expected}, "
                                     f"got {value!r}")
