"""Helpers shared by the subcommands: set lists, filter parameters, calibration choice,
running the filter on one recording."""
from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING

from ..core.errors import UkfOrientationError

if TYPE_CHECKING:  # pragma: no cover
    import numpy as np

    from ..core.data.calibration import Calibration
    from ..core.data.datasets import DataSet, ImuRecording
    from ..core.filter.params import FilterParams


class CommandError(UkfOrientationError):
    """A command-line request that cannot be carried out (unknown set, bad option mix)."""


# ---- argument types ------------------------------------------------------------------
def set_list(text: str) -> list[int]:
    """argparse type of ``--sets``: ``"1,2,5"`` → ``[1, 2, 5]`` (duplicates dropped)."""
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            n = int(part)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected comma-separated set numbers such as 1,2,3, got {text!r}") from None
        if n < 0:
            raise argparse.ArgumentTypeError(f"set numbers are >= 0, got {n}")
        if n not in out:
            out.append(n)
    if not out:
        raise argparse.ArgumentTypeError(f"expected at least one set number, got {text!r}")
    return out


#: = core.data.calibration_fit.REST_BIAS_MODES (written out: parsing the command line does not
#: import numpy; test_calibration holds the two equal)
REST_BIAS_MODES = ("gyro", "all", "none")


def add_filter_args(p: argparse.ArgumentParser) -> None:
    """``--calibration``, ``--rest-bias`` / ``--no-rest-bias``, ``--profile`` and
    ``--params``."""
    p.add_argument(
        "--calibration", metavar="FILE|datasheet", type=Path,
        help="calibration YAML of a .mat recording (from `ukf-orientation calibrate` or "
             "written by hand; a bare file name is also looked up in the package's config "
             "folders). Default: the one the profile names, for the ese650 profile the "
             "board's config/ese650_calibration.yaml (fitted on the public sets 1-6). "
             "'datasheet': the datasheet scales with both biases measured over the "
             "recording's initial rest period (accelerometer assuming the body is level "
             "there), which is also what --profile none uses.")
    p.add_argument(
        "--rest-bias", choices=REST_BIAS_MODES, default="gyro",
        help="with a calibration file (the profile's or --calibration): re-measure biases "
             "over the recording's initial rest period. 'gyro' (the default) replaces only "
             "the gyro bias, which drifts a little between recordings, and keeps the file's "
             "scales and accelerometer bias; 'all' also replaces the accelerometer bias "
             "assuming the body is level at rest (Calibration.from_rest); 'none' uses the "
             "file as is.")
    p.add_argument("--no-rest-bias", dest="rest_bias", action="store_const", const="none",
                   help="same as --rest-bias none")
    p.add_argument(
        "--profile", metavar="NAME|FILE", default=None,
        help="sensor profile (a ROS 2 parameters file, config/NAME.yaml) whose 'ukf' "
             "section sets the filter parameters and whose 'player' section's "
             "calibration_file is the default calibration of .mat recordings. Default: "
             "'ese650' for .mat recordings, the generic defaults for bags; 'none' for the "
             "generic defaults (and, on a .mat recording, the datasheet calibration).")
    p.add_argument(
        "--params", metavar="FILE", type=Path,
        help="YAML mapping of filter parameters (FilterParams field names) overriding the "
             "profile, e.g. 'velocity_std: 0.2'")


# ---- filter parameters ---------------------------------------------------------------
def load_params(path: Path | None, profile: str | None = None) -> "FilterParams":
    """:class:`FilterParams`: the generic defaults, then the ``ukf`` section of
    ``profile`` (a name or a file; None: none), then the overrides of the YAML mapping at
    ``path``.

    Raises :class:`FilterParamError` (naming the file) for a missing or unreadable file,
    a non-mapping, unknown keys and out-of-range or non-numeric values, and
    :class:`~ukf_orientation.core.filter.profiles.ProfileError` for a bad profile.
    """
    import yaml

    from ..core.yaml_numbers import safe_load
    from dataclasses import replace

    from ..core.filter.profiles import profile_params
    from ..core.filter.params import PARAMETER_SPECS, FilterParamError

    base = profile_params(profile)
    if path is None:
        return base
    path = Path(path)
    if not path.is_file():
        raise FilterParamError(f"{path}: no such filter parameter file")
    try:
        data = safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise FilterParamError(
            f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if data is None:
        return base
    if not isinstance(data, dict):
        raise FilterParamError(
            f"{path}: expected a mapping of filter parameters (name: value), "
            f"got {type(data).__name__}")
    known = list(PARAMETER_SPECS)
    unknown = sorted(str(k) for k in data if k not in known)
    if unknown:
        raise FilterParamError(
            f"{path}: unknown filter parameter(s) {', '.join(unknown)} "
            f"(known: {', '.join(known)})")
    for name in ("mean_iterations",):
        v = data.get(name)
        if isinstance(v, float) and math.isfinite(v) and v != int(v):
            lo, hi = PARAMETER_SPECS[name][1:3]
            raise FilterParamError(
                f"{path}: filter parameter '{name}' must be an integer in [{lo:g}, {hi:g}], "
                f"got {v!r}")
    try:
        return replace(base, **data)
    except FilterParamError as exc:
        raise FilterParamError(f"{path}: {exc}") from None


# ---- calibration ---------------------------------------------------------------------
def _calibration_call(fn, args: argparse.Namespace, profile: str | None):
    """``fn`` (a :mod:`~ukf_orientation.core.data.calibration_files` function) on the
    calibration the command uses: ``--calibration`` when given, else the one ``profile``
    names; an error of the profile's names the profile."""
    from ..core.data.calibration import CalibrationError
    from ..core.filter.profiles import profile_calibration

    given = getattr(args, "calibration", None)
    if given is not None:
        return fn(given)
    name = profile_calibration(profile)
    try:
        return fn(name)
    except CalibrationError as exc:
        raise CalibrationError(
            f"the {profile} profile's calibration_file {name!r}: {exc}; --calibration FILE "
            f"or --calibration datasheet runs without it") from None


def chosen_calibration(args: argparse.Namespace,
                       profile: str | None) -> "Calibration | None":
    """The calibration file a command applies to raw ``.mat`` recordings, loaded, or None
    for the datasheet: ``--calibration`` (a file, a bare file name of the package's
    ``config`` folders, or ``datasheet``), else the one the ``profile`` names (its
    ``player`` section's ``calibration_file``: the ``ese650`` profile's is the board's
    ``ese650_calibration.yaml``), else None. A missing or bad file raises
    :class:`~ukf_orientation.core.data.calibration.CalibrationError` (one line; for the
    profile's, naming the profile)."""
    from ..core.data.calibration_files import load_named_calibration

    return _calibration_call(load_named_calibration, args, profile)


def bag_params(args: argparse.Namespace, profile: str | None) -> "FilterParams":
    """The filter parameters of a bag's calibrated samples, as the ukf node takes them
    from the same profile: :func:`load_params`, then the ``gyro_scale_std`` of the
    calibration the profile's ``ukf`` section names (its ``calibration_file``: what the
    samples were calibrated with), as the node's ``calibration_file`` does."""
    from ..core.data.calibration import CalibrationError
    from ..core.data.calibration_files import load_named_calibration
    from ..core.filter.profiles import profile_calibration
    from ..core.filter.ukf import params_for

    params = load_params(getattr(args, "params", None), profile)
    name = profile_calibration(profile, "ukf")
    try:
        cal = load_named_calibration(name)
    except CalibrationError as exc:
        raise CalibrationError(f"the {profile} profile's ukf calibration_file {name!r}: "
                               f"{exc}") from None
    return params if cal is None else params_for(params, cal)


def calibration_path(args: argparse.Namespace, profile: str | None) -> "Path | None":
    """The file :func:`chosen_calibration` reads (None: the datasheet): an input of the
    command, which the output policy never lets an output replace."""
    from ..core.data.calibration_files import find_calibration

    return _calibration_call(find_calibration, args, profile)


def calibration_for(imu: "ImuRecording", cal: "Calibration | None",
                    rest_bias: str = "gyro") -> "Calibration":
    """The calibration used for one recording: the core's policy
    (:func:`~ukf_orientation.core.data.calibration_fit.calibration_for`), which the player node
    applies too (its ``rest_bias`` parameter)."""
    from ..core.data.calibration_fit import calibration_for as policy

    return policy(cal, imu.counts, imu.ts, rest_bias)


def profile_for(args: argparse.Namespace, mat: bool) -> str | None:
    """The profile a command uses: ``--profile`` if given, else the ESE650 profile for
    ``.mat`` recordings (``mat``) and none for bags."""
    from ..core.filter.profiles import MAT_PROFILE

    chosen = getattr(args, "profile", None)
    if chosen is not None:
        return chosen
    return MAT_PROFILE if mat else None


def profile_file(args: argparse.Namespace, mat: bool = False) -> "Path | None":
    """The file of the profile the command reads (:func:`profile_for`: ``--profile``, a
    name resolved in the package's ``config`` folders or a path, else the ESE650 profile
    for ``.mat`` recordings, ``mat``), or None (none, or ``none``): an input of the
    command, which the output policy never lets an output replace."""
    from ..core.filter.profiles import NO_PROFILE, find_profile

    chosen = profile_for(args, mat)
    if chosen is None or str(chosen) == NO_PROFILE:
        return None
    return find_profile(chosen)


def add_smooth_arg(p: argparse.ArgumentParser) -> None:
    """``--smooth``: the offline (forward–backward) estimate."""
    p.add_argument("--smooth", action="store_true",
                   help="offline: the forward filter, then the same filter backward in time "
                        "over the recording, the two fused per sample (a two-filter "
                        "smoother; the last sample is the forward estimate). Each part "
                        "between stamp resets is smoothed on its own; the ukf node stays "
                        "causal")


def add_stamp_args(p: argparse.ArgumentParser) -> None:
    """``--reset-on-time-jump`` and ``--reset-after-rejected``: the ukf node's stamp policy
    (:mod:`ukf_orientation.core.filter.stamp_resets`), offline."""
    p.add_argument("--reset-on-time-jump", type=float, default=None, metavar="S",
                   help="start the filter over where a stamp goes back by more than S "
                        "seconds, as the ukf node's parameter of that name (default: the "
                        "profile's, else 1); smaller steps back are rejected")
    p.add_argument("--reset-after-rejected", type=int, default=None, metavar="N",
                   help="start over after N samples in a row whose stamps did not advance, "
                        "as the ukf node's reset_after_rejected (default: the profile's, "
                        "else 100; 0: never)")


def stamp_policy(args: argparse.Namespace, profile: str | None):
    """The :class:`~ukf_orientation.core.filter.stamp_resets.StampResetPolicy` of a
    command: the options, else the ``ukf`` section of ``profile`` (the node's parameters
    ``reset_on_time_jump`` / ``reset_after_rejected``, as the node reads the same file),
    else the node's defaults."""
    from ..core.filter.profiles import NO_PROFILE, find_profile, load_profile
    from ..core.filter.stamp_resets import AFTER_REJECTED, TIME_JUMP, StampResetPolicy

    has_profile = profile not in (None, NO_PROFILE)
    section = load_profile(profile) if has_profile else {}
    jump = getattr(args, "reset_on_time_jump", None)
    after = getattr(args, "reset_after_rejected", None)
    # Where a bad value came from: the option, or the profile's file (its key).
    where = {name: (f"{find_profile(profile)}: ukf: parameter '{name}'"
                    if given is None and has_profile else f"--{name.replace('_', '-')}")
             for name, given in (("reset_on_time_jump", jump), ("reset_after_rejected", after))}
    jump = section.get("reset_on_time_jump", TIME_JUMP) if jump is None else jump
    after = section.get("reset_after_rejected", AFTER_REJECTED) if after is None else after
    if isinstance(jump, bool) or not isinstance(jump, (int, float)) or not (
            0.0 <= float(jump) <= 1e9):
        raise CommandError(f"{where['reset_on_time_jump']} must be a number in [0, 1e9] s, "
                           f"got {jump!r}")
    if isinstance(after, bool) or not isinstance(after, int) or not 0 <= after <= 1_000_000:
        raise CommandError(f"{where['reset_after_rejected']} must be a whole number in "
                           f"[0, 1000000], got {after!r}")
    return StampResetPolicy(float(jump), int(after))


def add_mag_args(p: argparse.ArgumentParser) -> None:
    """``--mag-topic`` and ``--no-mag`` (a bag's sensor_msgs/msg/MagneticField topic)."""
    p.add_argument("--mag-topic", metavar="TOPIC",
                   help="with a bag: the sensor_msgs/msg/MagneticField topic (tesla, REP "
                        "145; default: the bag's only one, if it has one; needed when it has "
                        "several): the heading is then absolute, ENU with magnetic north "
                        "along +y")
    p.add_argument("--no-mag", action="store_true",
                   help="with a bag: ignore its magnetometer topic (the 6-axis filter, "
                        "heading relative)")
    p.add_argument("--mag-calibration", metavar="FILE", type=Path,
                   help="magnetometer calibration YAML (from `ukf-orientation "
                        "calibrate-mag`: mag_bias T, mag_soft_iron 3x3) applied to the "
                        "bag's magnetometer readings")


def bag_mag_topic(bag: "BagReader", args: argparse.Namespace) -> str | None:
    """The magnetometer topic of the opened ``bag`` for the filter, or None (``--no-mag``,
    or no MagneticField topic and no ``--mag-topic``: then a warning for each topic named
    like a magnetometer that is not one)."""
    from ..bags.streams import choose_mag_topic

    topic = getattr(args, "mag_topic", None)
    cal_file = getattr(args, "mag_calibration", None)
    if getattr(args, "no_mag", False):
        if topic is not None or cal_file is not None:
            raise CommandError("--mag-topic / --mag-calibration and --no-mag exclude each "
                               "other")
        return None
    name = choose_mag_topic(bag, topic)
    if name is None:
        if cal_file is not None:
            raise CommandError(f"{bag.path}: --mag-calibration given, but the bag has no "
                               f"sensor_msgs/msg/MagneticField topic")
        _say_mag_like_topics(bag)
    return name


def bag_mag(stream: "MagStream", args: argparse.Namespace, imu_ns0: int):
    """The magnetometer of a bag for the filter: ``(stream`` with ``--mag-calibration``
    applied``, stamps in seconds relative to the IMU's first stamp ``imu_ns0``)``."""
    cal_file = getattr(args, "mag_calibration", None)
    if cal_file is not None:
        from ..core.data.mag_calibration import MagCalibration

        stream.field = MagCalibration.load(cal_file).apply(stream.field)
    return stream, (stream.ns - imu_ns0) / 1e9


def _say_mag_like_topics(bag: "BagReader") -> None:
    """One warning per topic named like a magnetometer that is not a MagneticField (a
    ``/imu/mag`` of another type gave a 6-axis run without a word)."""
    import sys

    from ..bags.streams import MAG_TYPE, mag_like_topics

    for name, msgtype in mag_like_topics(bag):
        print(f"ukf-orientation: warning: {Path(bag.path).name}: topic {name} is {msgtype}, "
              f"not {MAG_TYPE}: no magnetometer used (the 6-axis filter, heading relative); "
              f"--no-mag says so and silences this", file=sys.stderr)


def mag_note(counters) -> str | None:
    """What the filter did with the magnetometer samples, in words (None: none given)."""
    mag = getattr(counters, "mag", None)
    if mag is None:
        return None
    n = sum(mag.values())
    done = ", ".join(f"{k} {v}" for k, v in sorted(mag.items()) if v)
    return (f"magnetometer: {n} sample(s) ({done or 'none used'}); heading absolute (ENU, "
            f"magnetic north along +y)")


def _increasing(mts) -> "np.ndarray":
    """Mask of the samples whose stamp is after every one before it (the filter needs them
    in order; the others are what the node counts as out of order)."""
    import numpy as np

    keep = np.ones(mts.size, bool)
    if mts.size > 1:
        keep[1:] = mts[1:] > np.maximum.accumulate(mts)[:-1]
    return keep


def mag_parts(bounds: list[int], ts, mag_ts, mag_pos=None) -> "np.ndarray":
    """``(M,)`` the part (between the stamp policy's resets, ``bounds`` = ``[0, r1, ...,
    N]`` IMU indices) each magnetometer sample belongs to, each sample exactly one:

    * ``mag_pos`` ``(M,)`` given (a bag: how many IMU messages were logged before each
      magnetometer message): the part of the last IMU sample received before it, as the
      ukf node feeds it to the filter it has then (one received before any IMU sample: the
      first part);
    * else by stamp (``mag_ts``, s, the IMU's ``ts`` time base): the first part whose IMU
      stamps reach it (the last part for one after every IMU stamp)."""
    import numpy as np

    n_parts = len(bounds) - 1
    mag_ts = np.asarray(mag_ts, dtype=np.float64)
    starts = np.asarray(bounds[:-1])
    if mag_pos is not None:
        last_imu = np.maximum(np.asarray(mag_pos, dtype=np.int64) - 1, 0)
        return np.searchsorted(starts, last_imu, side="right") - 1
    ends = np.asarray([ts[b - 1] for b in bounds[1:]])
    part = np.full(mag_ts.size, n_parts - 1, dtype=np.int64)
    for k in range(n_parts - 1, -1, -1):        # the first part that reaches it wins
        part[mag_ts <= ends[k]] = k
    return part


def estimate_stream(ts, accel, gyro, gyro_valid, params: "FilterParams", *,
                    accel_valid=None, policy=None, source: str | None = None,
                    mag_ts=None, mag=None, mag_source: str | None = None, mag_pos=None,
                    smooth: bool = False, covariance: bool = False):
    """The filter over one stream as the ukf node runs it: where the stamp policy
    (``policy``, default the node's) says the node would reset, a fresh filter starts
    (:func:`~ukf_orientation.core.filter.stamp_resets.reset_points`). ``(orientations,
    counters summed over the parts, [(index, why), ...] of the resets)``. With ``source``
    (a name for the messages), units that cannot be right (an accelerometer in g, a gyro
    in deg/s: the node's detector, :mod:`ukf_orientation.core.filter.input_checks`) are
    said on stderr, one warning line each; ``mag_source`` names the magnetometer in its
    units warning (default ``source``).

    ``mag`` ``(M, 3)`` T at ``mag_ts`` ``(M,)`` s (the same time base as ``ts``): the
    magnetometer (:func:`~ukf_orientation.core.filter.ukf.estimate`); each sample belongs to
    one part (:func:`mag_parts`: by ``mag_pos``, the number of IMU samples received before
    it, as the node gets them; without it by its stamp), the part's filter gets those
    stamped from ``mag_max_age`` before its first IMU stamp to its last, those not after
    every earlier one dropped (counted as ``rejected_stamp``), those older counted as
    ``stale`` and those newer as ``dropped`` (the node would have queued them), so that
    every sample is counted once; the counters are a
    :class:`~ukf_orientation.core.filter.ukf.MagFilterCounters`.

    ``smooth``: each part smoothed (:func:`~ukf_orientation.core.filter.smoother.smooth`:
    the forward filter, then a backward one, fused; the counters are the forward's);
    ``covariance``: also the ``(N, 3, 3)`` orientation covariances (rad², world axes; the
    smoothed ones with ``smooth``), returned fourth."""
    from dataclasses import fields

    import numpy as np

    from ..core.filter.stamp_resets import reset_points
    from ..core.filter.ukf import FilterCounters, MagFilterCounters, estimate

    n = len(ts)
    ts = np.asarray(ts, dtype=np.float64)
    accel = np.asarray(accel, dtype=np.float64).reshape(n, 3)
    gyro = np.asarray(gyro, dtype=np.float64).reshape(n, 3)
    gv = np.ones(n, bool) if gyro_valid is None else np.asarray(gyro_valid, bool)
    av = np.ones(n, bool) if accel_valid is None else np.asarray(accel_valid, bool)
    usable = (np.isfinite(ts) & (~av | np.isfinite(accel).all(axis=1))
              & (~gv | np.isfinite(gyro).all(axis=1)))
    if source is not None:
        import sys

        from ..core.filter.input_checks import check_stream

        for w in check_stream(ts, accel, gyro, gv & usable, av & usable,
                              gravity=params.gravity):
            print(f"ukf-orientation: warning: {source}: {w}", file=sys.stderr)
    if mag is not None:
        mag = np.asarray(mag, dtype=np.float64).reshape(-1, 3)
        mag_ts = np.asarray(mag_ts, dtype=np.float64)
        if source is not None and mag.shape[0]:
            import sys

            from ..core.filter.input_checks import mag_norm_problem

            problem = mag_norm_problem(float(np.median(np.linalg.norm(mag[:10], axis=1))))
            if problem:
                print(f"ukf-orientation: warning: {mag_source or source}: {problem}",
                      file=sys.stderr)
    resets = reset_points(ts, usable, policy)
    bounds = [0] + [i for i, _ in resets] + [n]
    q = np.empty((n, 4))
    cov = np.empty((n, 3, 3)) if covariance else None
    total = FilterCounters() if mag is None else MagFilterCounters()
    part_of = None if mag is None else mag_parts(bounds, ts, mag_ts, mag_pos)
    for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        extra = {}
        if mag is not None:
            idx = np.flatnonzero(part_of == k)
            t_part = mag_ts[idx]
            older = t_part < ts[a] - params.mag_max_age
            newer = t_part > ts[b - 1]
            idx = idx[~older & ~newer]
            keep = _increasing(mag_ts[idx])
            extra = dict(mag=mag[idx[keep]], mag_ts=mag_ts[idx[keep]])
            for key, count in (("rejected_stamp", int((~keep).sum())),
                               ("stale", int(older.sum())), ("dropped", int(newer.sum()))):
                if count:
                    total.mag[key] = total.mag.get(key, 0) + count
        if smooth:
            from ..core.filter.smoother import smooth as smoothed

            res = smoothed(ts[a:b], accel[a:b], gyro[a:b], gv[a:b], params,
                           accel_valid=av[a:b], **extra)
            got = (res.q, res.cov, res.counters)
        else:
            got = estimate(ts[a:b], accel[a:b], gyro[a:b], gv[a:b], params,
                           accel_valid=av[a:b], return_counters=True,
                           covariance=covariance, **extra)
        q[a:b], c = got[0], got[-1]
        if covariance:
            cov[a:b] = got[1]
        for f in fields(FilterCounters):
            setattr(total, f.name, getattr(total, f.name) + getattr(c, f.name))
        for k, v in getattr(c, "mag", {}).items():
            total.mag[k] = total.mag.get(k, 0) + v
    return (q, total, resets) + ((cov,) if covariance else ())


def run_filter(imu: "ImuRecording", cal: "Calibration",
               params: "FilterParams", *, return_counters: bool = False, policy=None,
               smooth: bool = False, covariance: bool = False):
    """``(N, 4)`` body→world quaternions (w, x, y, z), one per IMU sample (with
    ``return_counters``: and the filter's counters; with ``covariance``: then the
    ``(N, 3, 3)`` covariances, :func:`estimate_stream`). The stamp policy as everywhere
    (:func:`estimate_stream`; a ``.mat`` recording's stamps increase, so it never resets);
    ``smooth``: the smoothed estimate."""
    from ..core.filter.ukf import params_for

    import sys

    from ..core.data.calibration import sensor_warnings

    accel, gyro, frozen = cal.apply(imu.counts)
    for w in sensor_warnings(imu.counts, frozen):
        print(f"ukf-orientation: warning: {imu.path.name}: {w}", file=sys.stderr)
    q, counters, _, *cov = estimate_stream(imu.ts, accel, gyro, ~frozen,
                                           params_for(params, cal), policy=policy,
                                           source=imu.path.name, smooth=smooth,
                                           covariance=covariance)
    out = (q,) + ((counters,) if return_counters else ()) + tuple(cov)
    return out[0] if len(out) == 1 else out


def reset_notes(resets, ts=None) -> list[str]:
    """The stamp policy's resets as phrases (the first three with their reason)."""
    if not resets:
        return []
    where = [f"{why} at sample {i}" + (f" (stamp {ts[i]:.6f})" if ts is not None else "")
             for i, why in resets[:3]]
    more = f" and {len(resets) - 3} more" if len(resets) > 3 else ""
    return [f"{len(resets)} reset(s) where the stamps went back ({'; '.join(where)}{more}): "
            f"a fresh filter from there on, as the ukf node does"]


def filter_notes(counters, params: "FilterParams", resets=(), ts=None) -> str:
    """What the filter had to do besides plain updates, as a clause for a summary line
    (empty when nothing): gaps longer than ``max_dt``, rejected samples, resets."""
    parts = filter_note_list(counters, params, resets, ts)
    return ("; filter: " + ", ".join(parts)) if parts else ""


def filter_note_list(counters, params: "FilterParams", resets=(), ts=None) -> list[str]:
    """:func:`filter_notes` as a list of phrases."""
    parts = []
    if counters.gaps:
        parts.append(f"{counters.gaps} gap(s) longer than max_dt {params.max_dt:g} s "
                     f"(integrated as max_dt, covariance inflated)")
    if counters.rejected_dt:
        parts.append(f"{counters.rejected_dt} sample(s) rejected: stamps that did not "
                     f"advance (each repeats the previous orientation)")
    if counters.rejected_nonfinite:
        parts.append(f"{counters.rejected_nonfinite} sample(s) rejected: non-finite values")
    parts += reset_notes(resets, ts)
    if counters.resets:
        parts.append(f"{counters.resets} health reset(s)")
    if getattr(counters, "gyro_missing", 0):
        parts.append(f"gyro treated as missing (frozen) in {counters.gyro_missing} sample(s)")
    if getattr(counters, "accel_missing", 0):
        parts.append(f"accelerometer marked missing in {counters.accel_missing} sample(s)")
    note = mag_note(counters)
    if note:
        parts.append(note)
    return parts


# ---- output files --------------------------------------------------------------------
def add_force_arg(p: argparse.ArgumentParser) -> None:
    """``--force``: replace existing output files that ukf_orientation did not write."""
    p.add_argument("--force", action="store_true",
                   help="replace output files that exist and were not written by "
                        "ukf_orientation (never an input, another output of this run, or "
                        "a file through a symbolic link)")


def check_outputs(args: argparse.Namespace, outputs, reads=()) -> None:
    """The output policy (:func:`ukf_orientation.core.outputs.check_outputs`) for a
    command's ``outputs`` (:class:`~ukf_orientation.core.outputs.Output`, None entries
    skipped) and its inputs ``reads``, before any work: one line (exit 2) for an output
    that would replace an input, another output, a file through a link, or (without
    ``--force``) a file the package did not write."""
    from ..core.outputs import check_outputs as policy

    policy(outputs, reads=reads, force=bool(getattr(args, "force", False)))


def output(path: Path | None, what: str, kind: str | None):
    """An :class:`~ukf_orientation.core.outputs.Output` (None when ``path`` is None: an
    option not given)."""
    from ..core.outputs import Output

    return None if path is None else Output(Path(path), what, kind)


def check_output(path: Path | None, what: str = "output file", reads=(),
                 kind: str | None = None) -> None:
    """:func:`check_outputs` for one output of ``kind`` (None: a file that is never
    replaced, e.g. a bag); replacing a file the package did not write is refused."""
    from ..core.outputs import check_outputs as policy

    policy([output(path, what, kind)], reads=reads)


# ---- data sets -----------------------------------------------------------------------
def vicon_sets(root: Path, wanted: list[int] | None) -> "list[DataSet]":
    """The sets with Vicon under ``root``, restricted to ``wanted`` (in that order)."""
    from ..core.data.datasets import find_sets

    have = find_sets(root, with_vicon=True)
    if wanted is None:
        return have
    by_number = {s.number: s for s in have}
    missing = [n for n in wanted if n not in by_number]
    if missing:
        raise CommandError(
            f"{root}: no set(s) {', '.join(map(str, missing))} with Vicon ground truth "
            f"(sets with Vicon: {', '.join(str(s.number) for s in have)})")
    return [by_number[n] for n in wanted]
