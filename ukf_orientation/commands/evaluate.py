"""``ukf-orientation evaluate DATA_ROOT|BAG``: score the filter against ground truth.

Prints one row per set and a ``mean`` row: RMS errors in degrees (roll, pitch, yaw, the
geodesic ``total`` and ``tilt`` — the inclination error, the angle between the true and
the estimated vertical; see :mod:`ukf_orientation.core.data.evaluation`) and the number of
ground-truth samples compared (the ``mean`` row gives their sum).

With a rosbag2 ``BAG``: the filter runs over its ``sensor_msgs/msg/Imu`` topic
(``--topic``; the generic defaults unless ``--profile``) — or ``--estimate est.csv`` (from
``estimate``) is scored instead — against a ``geometry_msgs/msg/QuaternionStamped`` or
``PoseStamped`` topic (``--truth-topic``; default the bag's only/first one), one row.
When the bag has a ``sensor_msgs/msg/MagneticField`` topic (``--mag-topic``; ``--no-mag``
ignores it) the filter uses it, its heading is absolute (ENU, magnetic north along +y: the
truth must be in that frame), and the row is scored **without** heading alignment; the
output says so and adds the heading (BROAD's definition) and total RMSE. An estimate CSV
is scored with its heading aligned (a CSV does not say whether a magnetometer made it)
unless ``--absolute-heading`` says its heading is absolute.

``--smooth`` scores the offline estimate instead of the causal one (sets and bags alike:
:mod:`ukf_orientation.core.filter.smoother`, the forward filter and the same filter
backward in time fused per sample); not with ``--estimate``.

Calibration, per set:

* default: the calibration the profile names (the ``ese650`` profile's: the board's
  ``config/ese650_calibration.yaml``, fitted on the public sets 1–6), with the gyro bias
  re-measured over the recording's rest period (``--rest-bias``, default ``gyro``);
* ``--calibration FILE``: that file, the same way;
* ``--calibration datasheet`` (or ``--profile none``): datasheet scales + both rest biases
  measured on that recording;
* a *factory* calibration (fitted by ``calibrate``, the board's included) scores the
  recordings it was fitted on in-sample: it names them by content (``fitted_on``: each
  recording's fingerprint, whatever its file is called now), such rows are marked ``*``,
  listed under ``in_sample`` in the JSON and a warning is printed — use
  ``--leave-one-out`` for a held-out score;
* ``--leave-one-out``: for each set N, a factory calibration fitted on all the *other*
  Vicon sets under DATA_ROOT scores set N (held out, as a user calibrating once with
  one motion-capture session and then recording new data); the profile's calibration is
  not used.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..core.atomic import atomic_open
from ._common import (
    CommandError, add_filter_args, add_force_arg, add_mag_args, add_smooth_arg,
    add_stamp_args,
    calibration_for,
    calibration_path, check_outputs, chosen_calibration, filter_note_list, load_params,
    output, profile_file, profile_for,
    run_filter, set_list, stamp_policy, vicon_sets,
)

METRICS = ("roll", "pitch", "yaw", "total", "tilt")
#: What the samples column counts (pano-eval --orientations counts the other side: the
#: orientations, at their own stamps; the same estimate and truth give two numbers).
SAMPLES_NOTE = ("samples: the ground-truth samples scored (those stamped within the "
                "estimate's span; the estimate interpolated to them)")


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "evaluate", help="score the filter against Vicon ground truth",
        description="Run the filter on every set with Vicon under DATA_ROOT and print RMS "
                    "errors in degrees (heading aligned over the first second).",
        epilog="A factory calibration (the ese650 profile's board calibration, the default, "
               "or a --calibration from `calibrate`) scores the recordings it was fitted on "
               "in-sample (rows marked *); --leave-one-out fits one on the other sets for "
               "each set instead (held out); --calibration datasheet uses none.")
    p.add_argument("data_root", metavar="DATA_ROOT|BAG", type=Path,
                   help="folder with imu/imuRawN.mat and vicon/viconRotN.mat, or a rosbag2 "
                        "bag with an Imu and a ground-truth orientation topic")
    p.add_argument("--topic", metavar="TOPIC",
                   help="with a bag: the sensor_msgs/msg/Imu topic (default: the only/first)")
    p.add_argument("--truth-topic", metavar="TOPIC",
                   help="with a bag: the ground-truth QuaternionStamped or PoseStamped topic "
                        "(default: the only/first)")
    p.add_argument("--estimate", metavar="est.csv", type=Path,
                   help="with a bag: score this estimate (stamp,qx,qy,qz,qw) instead of "
                        "running the filter")
    p.add_argument("--absolute-heading", action="store_true",
                   help="with --estimate: its heading is absolute (estimated with a "
                        "magnetometer, ENU with magnetic north along +y): score it without "
                        "heading alignment and print the heading and total RMSE")
    add_mag_args(p)
    p.add_argument("--sets", type=set_list, metavar="N,N,...",
                   help="only these sets (default: every set with Vicon)")
    add_filter_args(p)
    add_stamp_args(p)
    add_smooth_arg(p)
    p.add_argument("--leave-one-out", action="store_true",
                   help="score each set with a factory calibration fitted on the other "
                        "Vicon sets under DATA_ROOT: held-out figures (instead of the "
                        "profile's calibration; not with --calibration)")
    p.add_argument("--plots", metavar="DIR", type=Path,
                   help="write one PNG per set (roll/pitch/yaw vs time, estimate and Vicon)")
    p.add_argument("--json", metavar="FILE", type=Path, help="write the metrics as JSON")
    add_force_arg(p)
    return p


def format_table(rows: list[tuple[str, dict]], first: str = "set") -> str:
    """The metrics table; the first column as wide as its longest label (a bag's name is
    never cut: "onmono" and "ckjump" were two bags)."""
    width = max([6, len(first)] + [len(label) for label, _ in rows])
    head = f"{first:>{width}} " + " ".join(f"{m:>7}" for m in METRICS) + f" {'samples':>8}"
    lines = [head]
    for label, m in rows:
        lines.append(f"{label:>{width}} " + " ".join(f"{m[k]:7.2f}" for k in METRICS)
                     + f" {int(m['samples']):8d}")
    return "\n".join(lines)


def mean_metrics(per_set: list[dict]) -> dict:
    import numpy as np

    out = {k: float(np.mean([m[k] for m in per_set])) for k in METRICS}
    out["samples"] = int(sum(int(m["samples"]) for m in per_set))
    return out


def write_plot(path: Path, title: str, series: dict) -> None:
    """Three stacked subplots (roll, pitch, yaw in degrees vs time), estimate and Vicon;
    a PNG written atomically and marked as the package's plot."""
    import io

    import numpy as np

    from ..core.atomic import atomic_write_bytes
    from ..core.outputs import mark_png
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    t = series["t"] - series["t"][0]
    est = np.degrees(series["rpy_est"])
    true = np.degrees(series["rpy_true"])
    fig = Figure(figsize=(10, 7), constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 1, sharex=True)
    for i, (ax, name) in enumerate(zip(axes, ("roll", "pitch", "yaw"))):
        ax.plot(t, true[:, i], color="k", lw=1.2, label="Vicon")
        ax.plot(t, est[:, i], color="tab:red", lw=0.9, label="estimate")
        ax.set_ylabel(f"{name} [°]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right")
    axes[0].set_title(title)
    axes[-1].set_xlabel("time [s]")
    buf = io.BytesIO()
    fig.savefig(buf, dpi=100, format="png")
    atomic_write_bytes(path, mark_png(buf.getvalue(), "plot"))


def read_estimate_csv(path: Path):
    """``(stamps s, (N, 4) w, x, y, z)`` of a ``stamp,qx,qy,qz,qw`` CSV (``estimate``), in
    file order: the reader every command uses (a zero quaternion, a header without rows
    are refused as ``stitch`` and ``pano-eval`` refuse them); stamps may go back (scored
    part by part, :func:`score_parts`)."""
    from ._orientation_csv import read_orientation_csv

    return read_orientation_csv(path, increasing=False)


def score_parts(ts, q, true_ts, true_q, resets, *, align: bool = True):
    """Metrics of an estimate in stream order against the ground truth, scored in the
    parts between the stamp policy's ``resets`` (``[(index, why), ...]``: a fresh filter
    starts there, so each part gets its own heading alignment) and pooled; rows whose
    stamps do not advance within a part (samples the filter rejected: they repeat the
    previous orientation) are left out. ``(metrics dict, notes)``: what was left out, in
    words. ``align`` False: no heading alignment (an absolute heading), and the dict also
    has ``heading``, BROAD's heading RMSE (degrees)."""
    import numpy as np

    from ..core.data.evaluation import evaluate, pooled

    ts = np.asarray(ts, dtype=np.float64)
    bounds = [0] + [i for i, _ in resets] + [len(ts)]
    parts, headings, not_advancing, unscored = [], [], 0, 0
    for a, b in zip(bounds[:-1], bounds[1:]):
        t = ts[a:b]
        keep = np.ones(t.size, bool)
        keep[1:] = t[1:] > np.maximum.accumulate(t)[:-1]
        not_advancing += int((~keep).sum())
        try:
            m, series = evaluate(t[keep], np.asarray(q)[a:b][keep], true_ts, true_q,
                                 align_seconds=1.0 if align else None)
            parts.append(m)
            headings.append(series["heading"])
        except ValueError:               # this part does not overlap the ground truth
            unscored += b - a
    if not parts:
        raise ValueError("the estimate and the ground truth do not overlap in time")
    notes = []
    if len(bounds) > 2:
        notes.append(f"scored in {len(bounds) - 1} parts (the filter starts over at each "
                     f"of the {len(bounds) - 2} reset(s)), "
                     f"{'the heading aligned in each, ' if align else ''}pooled")
    if not_advancing:
        notes.append(f"{not_advancing} row(s) whose stamps did not advance left out "
                     f"(rejected samples)")
    if unscored:
        notes.append(f"{unscored} sample(s) in parts outside the ground truth's time span "
                     f"not scored")
    out = pooled(parts).as_dict()
    if not align:
        h = np.concatenate(headings)
        out["heading"] = float(np.degrees(np.sqrt(np.mean(np.square(h)))))
    return out, notes


#: The options of the filter run that an ``--estimate`` CSV makes moot: (attribute, the
#: option, its value when not given).
_FILTER_ONLY = (("topic", "--topic", None), ("mag_topic", "--mag-topic", None),
                ("no_mag", "--no-mag", False), ("mag_calibration", "--mag-calibration", None),
                ("calibration", "--calibration", None), ("params", "--params", None),
                ("rest_bias", "--rest-bias", "gyro"), ("smooth", "--smooth", False))


def _refuse_filter_options(args: argparse.Namespace) -> None:
    """With ``--estimate`` the filter does not run: the options that only act on it are
    refused in one line instead of being ignored (the profile and the stamp options still
    apply: they decide where the estimate is scored in parts)."""
    given = [opt for attr, opt, unset in _FILTER_ONLY if getattr(args, attr, unset) != unset]
    if given:
        raise CommandError(f"{', '.join(given)}: appl{'ies' if len(given) == 1 else 'y'} "
                           f"when the filter runs, not to --estimate (the CSV is scored as "
                           f"it is: its heading aligned, or absolute with "
                           f"--absolute-heading); drop {'it' if len(given) == 1 else 'them'}")


def run_bag(args: argparse.Namespace) -> int:
    """One row: the filter (or ``--estimate``) over the bag against its ground truth,
    under the ukf node's stamp policy (it says what it dropped)."""
    from ..bags.streams import read_orientations
    from ..core.filter.stamp_resets import reset_points
    from .estimate import estimate_bag

    if args.leave_one_out or args.sets is not None or args.plots is not None:
        raise CommandError("--sets, --leave-one-out and --plots apply to a data root, not "
                           "to a bag")
    check_outputs(args, [output(args.json, "JSON file", "metrics")],
                  reads=[args.data_root, args.estimate, args.calibration, args.params,
                         args.mag_calibration, profile_file(args)])
    if args.absolute_heading and args.estimate is None:
        raise CommandError("--absolute-heading applies to --estimate; when the filter runs, "
                           "the bag's magnetometer decides (used: no heading alignment)")
    if args.estimate is not None:
        _refuse_filter_options(args)
    mag = None
    if args.estimate is not None:
        truth_topic, t_ns, t_q = read_orientations(args.data_root, args.truth_topic)
        ts, q = read_estimate_csv(args.estimate)
        source, params = str(args.estimate), None
        resets = reset_points(ts, None, stamp_policy(args, profile_for(args, mat=False)))
        notes = []
    else:
        # One read of the bag: the IMU, its magnetometer and the ground truth together.
        stream, q, counters, params, resets, mag, truth = estimate_bag(args.data_root, args,
                                                                       truth=True)
        truth_topic, t_ns, t_q = truth
        ts = stream.ts
        source = f"{stream.topic} ({'smoothed' if args.smooth else 'filter'})"
        notes = [f"filter: {n}" for n in filter_note_list(counters, params, resets, ts)]
    try:
        absolute = mag is not None or args.absolute_heading
        m, scored = score_parts(ts, q, t_ns / 1e9, t_q, resets, align=not absolute)
    except ValueError as exc:
        raise CommandError(f"{args.data_root}: {exc}") from None
    if args.estimate is not None and resets:
        from ._common import reset_notes

        notes += reset_notes(resets, ts)
    if mag is not None:
        how = "smoothed" if args.smooth else "filter"
        source = f"{stream.topic} + {mag.topic} ({how} with the magnetometer)"
        scored.insert(0, "magnetometer used: heading absolute, scored WITHOUT heading "
                         "alignment (the truth's frame must be ENU with magnetic north "
                         "along +y)")
    elif absolute:
        scored.insert(0, "--absolute-heading: scored WITHOUT heading alignment (the "
                         "estimate's and the truth's frames must both be ENU with magnetic "
                         "north along +y)")
    print(f"estimate: {source}; ground truth: {truth_topic}")
    for note in notes + scored:
        print(f"note: {note}")
    print(format_table([(args.data_root.resolve().name or "bag", m)], first="bag"))
    print(f"inclination RMSE (tilt): {m['tilt']:.2f}°")
    print(SAMPLES_NOTE)
    if absolute:
        print(f"heading RMSE (no alignment): {m['heading']:.2f}°; total RMSE (no "
              f"alignment): {m['total']:.2f}°")
    m["inclination"] = m["tilt"]
    if args.json is not None:
        doc = {"written_by": "ukf-orientation evaluate", "bag": str(args.data_root),
               "estimate": source, "truth_topic": truth_topic, "notes": notes + scored,
               "magnetometer": mag.topic if mag is not None else None,
               "heading_aligned": not absolute,
               "metrics": m, "params": params.as_dict() if params else None}
        with atomic_open(args.json, "w") as fh:
            json.dump(doc, fh, indent=2)
            fh.write("\n")
    return 0


def _check_outputs(args, sets, cal_path) -> None:
    """The JSON and the plots (``DIR/setN.png`` per set) against the output policy before
    any set is scored; ``DIR`` is created (with its parents) once nothing is refused."""
    from ..core.outputs import refuse_inputs

    reads = [args.data_root, args.estimate, cal_path, args.params,
             profile_file(args, mat=True)]
    outputs = [output(args.json, "JSON file", "metrics")]
    check_outputs(args, outputs, reads)
    if args.plots is None:
        return
    if args.plots.exists() and not args.plots.is_dir():
        raise CommandError(f"{args.plots}: is a file, expected a folder for the plots")
    outputs += [output(args.plots / f"set{s.number}.png", f"plot of set {s.number}", "plot")
                for s in sets]
    for o in outputs[1:]:                 # before the folder is made: never among the inputs
        refuse_inputs(o.path, o.what, [Path(r) for r in reads if r is not None])
    args.plots.mkdir(parents=True, exist_ok=True)
    check_outputs(args, outputs, reads)


def fitted_on(cal, imu, number: int) -> bool:
    """Whether the factory calibration ``cal`` was fitted on this recording (``imu``, set
    ``number``): by the recording's fingerprint when ``cal`` names its recordings
    (``fitted_on``), else by the set labels of its ``source`` (a file written before
    ``fitted_on`` existed)."""
    from ..core.data.calibration_fit import factory_sets

    if cal is None:
        return False
    if cal.fitted_on:
        return cal.fitted_on_recording(imu.fingerprint()) is not None
    return str(number) in (factory_sets(cal) or [])


def _in_sample_warning(name, cal_file, in_sample: list[int]) -> None:
    """One warning line: the calibration ``name`` scores these sets in-sample."""
    from ..core.data.calibration_fit import factory_sets

    print(f"ukf-orientation: warning: {name} was fitted on set(s) "
          f"{', '.join(factory_sets(cal_file) or [])}: set(s) "
          f"{', '.join(map(str, in_sample))} here are those recordings and are scored "
          f"in-sample (marked *); --leave-one-out gives held-out figures",
          file=sys.stderr)


def _score_sets(args, sets, cal_file, params):
    """The filter over each set against its Vicon: table rows, metrics, calibration
    source per set and the sets scored in-sample (the calibration was fitted on their
    recording: :func:`fitted_on`; a plot each with ``--plots``)."""
    from ..core.data.calibration_fit import fit_calibration
    from ..core.data.evaluation import evaluate

    all_vicon = vicon_sets(args.data_root, None) if args.leave_one_out else []
    if args.leave_one_out and len(all_vicon) < 2:
        raise CommandError(f"{args.data_root}: --leave-one-out needs at least two sets with Vicon")
    loaded: dict[int, tuple] = {}

    def recordings(s):
        if s.number not in loaded:
            loaded[s.number] = (s.imu(), s.vicon())
        return loaded[s.number]

    rows, per_set, sources, in_sample = [], {}, {}, []
    for s in sets:
        imu, vicon = recordings(s)
        if args.leave_one_out:
            base = fit_calibration([recordings(o) for o in all_vicon if o.number != s.number])
        else:
            base = cal_file
        if fitted_on(base, imu, s.number):
            in_sample.append(s.number)
        cal = calibration_for(imu, base, args.rest_bias)
        q = run_filter(imu, cal, params, smooth=args.smooth)
        try:
            metrics, series = evaluate(imu.ts, q, vicon.ts, vicon.quats)
        except ValueError as exc:
            raise CommandError(f"set {s.number}: {exc}") from None
        m = metrics.as_dict()
        per_set[s.number] = m
        sources[s.number] = cal.source
        label = f"{s.number}*" if s.number in in_sample else str(s.number)
        rows.append((label, m))
        if args.plots is not None:
            write_plot(args.plots / f"set{s.number}.png",
                       f"set {s.number}: {cal.source}", series)
    return rows, per_set, sources, in_sample


def _calibration_description(args, cal_file, profile) -> str:
    if args.leave_one_out:
        description = "leave-one-out factory calibration"
    elif cal_file is None:
        description = "datasheet + rest biases"
    else:
        description = cal_file.source
        if args.calibration is None:
            description += f" (named by the {profile} profile)"
    if cal_file is not None or args.leave_one_out:
        description += {"gyro": " + rest gyro bias", "all": " + rest biases",
                        "none": ""}[args.rest_bias]
    return description


def run(args: argparse.Namespace) -> int:
    from ..core.filter.profiles import MAT_PROFILE

    if (args.data_root / "metadata.yaml").is_file():
        return run_bag(args)
    if (args.topic is not None or args.truth_topic is not None or args.estimate is not None
            or args.mag_topic is not None or args.no_mag or args.mag_calibration is not None):
        raise CommandError("--topic, --truth-topic, --estimate, --mag-topic, --no-mag and "
                           "--mag-calibration apply to a bag; "
                           f"{args.data_root} is not one (no metadata.yaml)")
    if args.leave_one_out and args.calibration is not None:
        raise CommandError("--leave-one-out fits its own calibrations; drop --calibration")
    profile = args.profile if args.profile is not None else MAT_PROFILE
    params = load_params(args.params, profile)
    # --leave-one-out fits its own: the profile's calibration is neither read nor used.
    cal_path = None if args.leave_one_out else calibration_path(args, profile)
    cal_file = None if args.leave_one_out else chosen_calibration(args, profile)
    sets = vicon_sets(args.data_root, args.sets)
    _check_outputs(args, sets, cal_path)
    rows, per_set, sources, in_sample = _score_sets(args, sets, cal_file, params)
    if in_sample and args.leave_one_out:      # one recording under two set numbers
        print(f"ukf-orientation: warning: set(s) {', '.join(map(str, in_sample))}: the same "
              f"recording is among the other sets too, so its leave-one-out calibration was "
              f"fitted on it: scored in-sample (marked *)", file=sys.stderr)
    elif in_sample:
        name = (str(args.calibration) if args.calibration is not None
                else f"the {profile} profile's calibration {cal_path}")
        _in_sample_warning(name, cal_file, in_sample)
    mean = mean_metrics(list(per_set.values()))
    mean["inclination"] = mean["tilt"]
    rows.append(("mean*" if in_sample else "mean", mean))
    description = _calibration_description(args, cal_file, profile)
    print(f"calibration: {description}; filter profile: {profile}"
          f"{'; smoothed (forward and backward)' if args.smooth else ''}")
    print(format_table(rows))
    print(f"inclination RMSE (the tilt column), mean over the sets: {mean['tilt']:.2f}°")
    print(SAMPLES_NOTE)
    if in_sample:
        held = [n for n in per_set if n not in in_sample]
        print(f"* in-sample: the calibration was fitted on this recording (the mean "
              f"includes {len(in_sample)} such set(s)"
              + (f"; held out: set(s) {', '.join(map(str, held))}" if held else "")
              + "); --leave-one-out gives held-out figures")
    elif not args.leave_one_out and cal_file is not None and cal_file.fitted_on:
        print("held out: the calibration was fitted on none of these recordings")
    if args.json is not None:
        doc = {
            "written_by": "ukf-orientation evaluate",
            "sets": {str(n): m for n, m in per_set.items()},
            "mean": mean,
            "calibration": description,
            "calibration_file": None if cal_path is None else str(cal_path),
            "set_calibrations": {str(n): src for n, src in sources.items()},
            "in_sample": in_sample,
            "rest_bias": args.rest_bias if (cal_file is not None or args.leave_one_out)
            else "all (datasheet)",
            "profile": profile,
            "params": params.as_dict(),
        }
        with atomic_open(args.json, "w") as fh:
            json.dump(doc, fh, indent=2)
            fh.write("\n")
    return 0
