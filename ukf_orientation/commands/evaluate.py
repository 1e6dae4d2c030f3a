"""``ukf-orientation evaluate DATA_ROOT``: score the filter against Vicon on every set.

Prints one row per set and a ``mean`` row: RMS errors in degrees (roll, pitch, yaw, the
geodesic ``total`` and ``tilt``, see :mod:`ukf_orientation.core.evaluation`) and the
number of Vicon samples compared (the ``mean`` row gives their sum).

Calibration, per set:

* default: datasheet scales + both rest biases measured on that recording;
* ``--calibration FILE``: the file, with the gyro bias re-measured over the recording's
  rest period (``--rest-bias``, default ``gyro``). A *factory* calibration (fitted by
  ``calibrate``) scores the sets it was fitted on in-sample: such rows are marked ``*``,
  listed under ``in_sample`` in the JSON and a warning is printed — use
  ``--leave-one-out`` for a fair score;
* ``--leave-one-out``: for each set N, a factory calibration fitted on all the *other*
  Vicon sets under DATA_ROOT scores set N (out-of-sample, as a user calibrating once with
  one motion-capture session and then recording new data).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ._common import (
    CommandError, add_filter_args, calibration_for, check_output, load_calibration, load_params,
    run_filter, set_list, vicon_sets,
)

METRICS = ("roll", "pitch", "yaw", "total", "tilt")


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "evaluate", help="score the filter against Vicon ground truth",
        description="Run the filter on every set with Vicon under DATA_ROOT and print RMS "
                    "errors in degrees (heading aligned over the first second).",
        epilog="A factory --calibration scores the sets it was fitted on in-sample (rows "
               "marked *); --leave-one-out fits one on the other sets for each set instead.")
    p.add_argument("data_root", metavar="DATA_ROOT", type=Path,
                   help="folder with imu/imuRawN.mat and vicon/viconRotN.mat")
    p.add_argument("--sets", type=set_list, metavar="N,N,...",
                   help="only these sets (default: every set with Vicon)")
    add_filter_args(p)
    p.add_argument("--leave-one-out", action="store_true",
                   help="score each set with a factory calibration fitted on the other "
                        "Vicon sets under DATA_ROOT (not with --calibration)")
    p.add_argument("--plots", metavar="DIR", type=Path,
                   help="write one PNG per set (roll/pitch/yaw vs time, estimate and Vicon)")
    p.add_argument("--json", metavar="FILE", type=Path, help="write the metrics as JSON")
    return p


def format_table(rows: list[tuple[str, dict]]) -> str:
    head = f"{'set':>6} " + " ".join(f"{m:>7}" for m in METRICS) + f" {'samples':>8}"
    lines = [head]
    for label, m in rows:
        lines.append(f"{label:>6} " + " ".join(f"{m[k]:7.2f}" for k in METRICS)
                     + f" {int(m['samples']):8d}")
    return "\n".join(lines)


def mean_metrics(per_set: list[dict]) -> dict:
    import numpy as np

    out = {k: float(np.mean([m[k] for m in per_set])) for k in METRICS}
    out["samples"] = int(sum(int(m["samples"]) for m in per_set))
    return out


def write_plot(path: Path, title: str, series: dict) -> None:
    """Three stacked subplots (roll, pitch, yaw in degrees vs time), estimate and Vicon."""
    import numpy as np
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
    fig.savefig(path, dpi=100)


def run(args: argparse.Namespace) -> int:
    from ..core.calibration_fit import factory_sets, fit_calibration
    from ..core.evaluation import evaluate

    if args.leave_one_out and args.calibration is not None:
        raise CommandError("--leave-one-out fits its own calibrations; drop --calibration")
    check_output(args.json, "JSON file")
    params = load_params(args.params)
    cal_file = load_calibration(args.calibration)
    sets = vicon_sets(args.data_root, args.sets)
    if args.plots is not None:
        args.plots.mkdir(parents=True, exist_ok=True)

    in_sample: list[int] = []
    fitted_on = factory_sets(cal_file) if cal_file is not None else None
    if fitted_on is not None:
        in_sample = [s.number for s in sets if str(s.number) in fitted_on]
        if in_sample:
            print(f"ukf-orientation: warning: {args.calibration} was fitted on sets "
                  f"{', '.join(fitted_on)}; set(s) {', '.join(map(str, in_sample))} are "
                  f"scored in-sample (marked *); use --leave-one-out for a fair score",
                  file=sys.stderr)

    all_vicon = vicon_sets(args.data_root, None) if args.leave_one_out else []
    loaded: dict[int, tuple] = {}

    def recordings(s):
        if s.number not in loaded:
            loaded[s.number] = (s.imu(), s.vicon())
        return loaded[s.number]

    if args.leave_one_out and len(all_vicon) < 2:
        raise CommandError(f"{args.data_root}: --leave-one-out needs at least two sets with Vicon")

    rows, per_set, sources = [], {}, {}
    for s in sets:
        imu, vicon = recordings(s)
        if args.leave_one_out:
            base = fit_calibration([recordings(o) for o in all_vicon if o.number != s.number])
        else:
            base = cal_file
        cal = calibration_for(imu, base, args.rest_bias)
        q = run_filter(imu, cal, params)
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

    mean = mean_metrics(list(per_set.values()))
    rows.append(("mean", mean))
    if args.leave_one_out:
        description = "leave-one-out factory calibration"
    elif cal_file is None:
        description = "datasheet + rest biases"
    else:
        description = cal_file.source
    if cal_file is not None or args.leave_one_out:
        description += {"gyro": " + rest gyro bias", "all": " + rest biases",
                        "none": ""}[args.rest_bias]
    print(f"calibration: {description}")
    print(format_table(rows))
    if in_sample:
        print("* in-sample: the calibration was fitted on this set")

    if args.json is not None:
        doc = {
            "sets": {str(n): m for n, m in per_set.items()},
            "mean": mean,
            "calibration": description,
            "set_calibrations": {str(n): src for n, src in sources.items()},
            "in_sample": in_sample,
            "rest_bias": args.rest_bias if (cal_file is not None or args.leave_one_out)
            else "all (datasheet)",
            "params": params.as_dict(),
        }
        with open(args.json, "w") as fh:
            json.dump(doc, fh, indent=2)
            fh.write("\n")
    return 0
