"""Sensor profiles: ROS 2 parameters files that tune the filter (and the player) for one
board, e.g. ``config/ese650.yaml`` for the ESE650 rig.

A profile is nothing more than a parameters file (``<node>: ros__parameters: {...}``): the
ukf node takes it with ``--ros-args --params-file``, the launch file and ``run`` pass it
to the nodes, and the command line reads its ``ukf`` section (filter parameters) and its
``player`` section (message covariances). Everything that reads ESE650 ``.mat``
recordings applies :data:`MAT_PROFILE` unless told otherwise; a bag or a live driver gets
the generic defaults (:class:`~.params.FilterParams`) unless a profile is named. A board's
profile also names the board's calibration (``calibration_file`` of its ``player`` and
``ukf`` sections: :func:`profile_calibration`), which the raw recordings are calibrated
with unless ``--calibration`` says otherwise.

Profiles are found by name in the package's ``config`` folder wherever it is installed
(a source checkout or editable install, a pip install's ``share/ukf_orientation/config``,
a colcon install's share folder); a path to a file works too.
"""
from __future__ import annotations

import os
from dataclasses import fields, replace
from pathlib import Path

from ..config_dirs import config_dirs
from ..errors import UkfOrientationError
from .params import FilterParamError, FilterParams

__all__ = ["ProfileError", "MAT_PROFILE", "NO_PROFILE", "MAT_CALIBRATION", "profile_dirs",
           "find_profile", "load_profile", "profile_params", "profile_calibration",
           "available_profiles", "parameters_file_text"]

#: The profile applied to ESE650 ``.mat`` recordings by default.
MAT_PROFILE = "ese650"
#: The name that asks for the generic defaults.
NO_PROFILE = "none"
#: The board calibration the :data:`MAT_PROFILE` names (``calibration_file`` of its
#: ``player`` and ``ukf`` sections), a file of the package's ``config`` folders fitted by
#: ``make board-calibration``.
MAT_CALIBRATION = "ese650_calibration.yaml"


class ProfileError(UkfOrientationError):
    """A profile cannot be found or read, or holds a bad value."""


def profile_dirs() -> list[Path]:
    """Folders searched for ``<name>.yaml``, in order (the package's ``config`` folders:
    :func:`~ukf_orientation.core.config_dirs.config_dirs`)."""
    return config_dirs()


def available_profiles() -> list[str]:
    """Names of the profiles found (every ``*.yaml`` with a ``ukf`` section)."""
    names = set()
    for d in profile_dirs():
        if d.is_dir():
            for f in d.glob("*.yaml"):
                try:
                    _read(f)
                except ProfileError:
                    continue
                names.add(f.stem)
    return sorted(names)


def find_profile(name: str | os.PathLike) -> Path:
    """The file of profile ``name`` (a name such as ``ese650`` or a path to a YAML file)."""
    text = str(name)
    path = Path(text)
    if text.endswith((".yaml", ".yml")) or os.sep in text or path.is_file():
        if not path.is_file():
            raise ProfileError(f"{path}: no such profile file")
        return path
    for d in profile_dirs():
        candidate = d / f"{text}.yaml"
        if candidate.is_file():
            return candidate
    known = ", ".join(available_profiles()) or "none found"
    raise ProfileError(f"unknown profile {text!r} (known: {known}; or give a path to a "
                       f"parameters file)")


def _read(path: Path) -> dict:
    import yaml

    from ..yaml_numbers import safe_load

    try:
        data = safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ProfileError(f"{path}: not a readable YAML parameters file ({first})") from None
    if not isinstance(data, dict) or not isinstance(data.get("ukf"), dict) or not isinstance(
            data["ukf"].get("ros__parameters"), dict):
        raise ProfileError(f"{path}: not a profile: expected 'ukf: ros__parameters: {{...}}'")
    return data


def load_profile(name: str | os.PathLike, node: str = "ukf") -> dict:
    """The ``ros__parameters`` mapping of ``node`` in profile ``name`` (empty if the
    profile has no section for that node)."""
    path = find_profile(name)
    data = _read(path)
    section = data.get(node) or {}
    if not isinstance(section, dict):
        raise ProfileError(f"{path}: section '{node}' must be a mapping")
    params = section.get("ros__parameters") or {}
    if not isinstance(params, dict):
        raise ProfileError(f"{path}: '{node}: ros__parameters' must be a mapping")
    return dict(params)


def profile_params(name: str | os.PathLike | None,
                   base: FilterParams | None = None) -> FilterParams:
    """``base`` (default: the generic defaults) with the filter parameters of profile
    ``name``; ``None`` or ``"none"`` leaves ``base`` as it is. The profile's other ukf
    node parameters (frames, QoS) are ignored here."""
    base = base or FilterParams()
    if name is None or str(name) == NO_PROFILE:
        return base
    path = find_profile(name)
    values = load_profile(path, "ukf")
    known = {f.name for f in fields(FilterParams)}
    changes = {k: v for k, v in values.items() if k in known}
    try:
        return replace(base, **changes)
    except FilterParamError as exc:
        raise ProfileError(f"{path}: {exc}") from None
    except TypeError as exc:
        raise ProfileError(f"{path}: {exc}") from None


def profile_calibration(name: str | os.PathLike | None, node: str = "player") -> str | None:
    """The calibration the profile ``name`` names for its board: the ``calibration_file``
    of its ``node`` section (``player``: what the raw recordings are calibrated with;
    ``ukf``: what the filter's samples were calibrated with, whose ``gyro_scale_std`` it
    takes) — a calibration YAML, a bare file name of the package's ``config`` folders, or
    ``datasheet`` (see :mod:`ukf_orientation.core.data.calibration_files`) — or None
    (``none``, no profile, or a profile that names none)."""
    if name is None or str(name) == NO_PROFILE:
        return None
    path = find_profile(name)
    value = load_profile(path, node).get("calibration_file")
    if value is None or value == "":
        return None
    if not isinstance(value, str):
        raise ProfileError(f"{path}: '{node}: calibration_file' must be a string (a "
                           f"calibration file name), got {value!r}")
    return value


def _yaml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_yaml_value(x) for x in v) + "]"
    if isinstance(v, float):
        text = repr(v)
        mantissa, _, exp = text.partition("e")
        return f"{mantissa}.0e{exp}" if exp and "." not in mantissa else text
    if isinstance(v, int):
        return str(v)
    return "'" + str(v).replace("'", "''") + "'"


def parameters_file_text(sections: dict[str, dict], header: str = "",
                         comments: dict[str, str] | None = None) -> str:
    """A ROS 2 parameters file: ``{node: {name: value}}`` → YAML text with an optional
    ``header`` (comment lines) and a trailing comment per parameter name (``comments``).
    Floats keep a decimal point (``1.0e-05``), which every YAML reader takes as a float
    (PyYAML's YAML 1.1 reads a bare ``1e-05`` as a string)."""
    comments = comments or {}
    lines = [f"# {ln}" if ln else "#" for ln in header.splitlines()]
    for node, params in sections.items():
        lines += [f"{node}:", "  ros__parameters:"]
        for name, value in params.items():
            c = comments.get(name)
            lines.append(f"    {name}: {_yaml_value(value)}" + (f"  # {c}" if c else ""))
    return "\n".join(lines) + "\n"
