"""``ukf-orientation calibrate DATA_ROOT -o calib.yaml``: fit a factory calibration.

Fits per-axis bias and signed scale of the gyro and the accelerometer against the Vicon
sets under DATA_ROOT (see :mod:`ukf_orientation.core.data.calibration_fit`), writes them as a
calibration YAML (``--calibration`` of ``estimate``/``evaluate``; the comment lines name
the command and the recordings, ``fitted_on`` their fingerprints) and prints the values,
their ratio to the datasheet and the per-axis residuals. The ESE650 board's own
``config/ese650_calibration.yaml`` is written this way (``make board-calibration``).
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

from ._common import add_force_arg, check_outputs, output, set_list, vicon_sets


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "calibrate", help="fit a factory calibration against Vicon",
        description="Fit the IMU's per-axis biases and signed scales against Vicon ground "
                    "truth and write them as calibration YAML.")
    p.add_argument("data_root", metavar="DATA_ROOT", type=Path,
                   help="folder with imu/imuRawN.mat and vicon/viconRotN.mat")
    p.add_argument("-o", "--output", metavar="calib.yaml", type=Path, required=True,
                   help="calibration YAML to write")
    p.add_argument("--sets", type=set_list, metavar="N,N,...",
                   help="fit on these sets only (default: every set with Vicon)")
    add_force_arg(p)
    return p


def format_report(fit) -> str:
    from ..core.data.calibration import Calibration

    ds = Calibration.datasheet()
    cal = fit.calibration
    deg = math.degrees
    lines = [f"calibration: {cal.source}",
             f"{'':22}{'x':>12}{'y':>12}{'z':>12}"]

    def row(name, values, fmt="{:12.4f}"):
        lines.append(f"{name:22}" + "".join(fmt.format(v) for v in values))

    row("gyro bias [counts]", cal.gyro_bias, "{:12.3f}")
    row("gyro scale [°/s/count]", [deg(v) for v in cal.gyro_scale], "{:12.5f}")
    row("  vs datasheet", [a / b for a, b in zip(cal.gyro_scale, ds.gyro_scale)])
    row("accel bias [counts]", cal.accel_bias, "{:12.3f}")
    row("accel scale [mg/count]", [v / 9.80665 * 1e3 for v in cal.accel_scale], "{:12.4f}")
    row("  vs datasheet", [a / b for a, b in zip(cal.accel_scale, ds.accel_scale)])
    row("gyro resid. RMS [°/s]", [deg(v) for v in fit.gyro_residual_rms], "{:12.3f}")
    row("  datasheet scales", [deg(v) for v in fit.gyro_residual_rms_datasheet], "{:12.3f}")
    row("accel resid. RMS [m/s²]", fit.accel_residual_rms, "{:12.4f}")
    row("  datasheet scales", fit.accel_residual_rms_datasheet, "{:12.4f}")
    lines.append(f"samples: gyro {fit.gyro_samples}, accelerometer (quasi-static) "
                 f"{fit.accel_samples}")
    lines.append(f"{'set':>6}{'vicon lag [ms]':>16}{'corr':>7}"
                 f"{'gyro bias x, y, z [counts]':>32}{'gyro n':>8}{'accel n':>8}")
    for s in fit.sets:
        bias = ", ".join(f"{b:.2f}" for b in s.gyro_bias)
        lines.append(f"{s.label:>6}{s.time_offset * 1e3:16.1f}{s.offset_correlation:7.3f}"
                     f"{bias:>32}{s.gyro_samples:8d}{s.accel_samples:8d}")
    lines.extend(f"note: {n}" for n in fit.notes)
    return "\n".join(lines)


def file_header(args: argparse.Namespace, sets) -> str:
    """The comment lines of the written file: the command that wrote it and the
    recordings it was fitted on (their fingerprints are ``fitted_on``), so that the fit
    can be made again."""
    root = Path(args.data_root)

    def rel(path: Path) -> str:
        try:
            return str(path.relative_to(root))
        except ValueError:
            return str(path)

    numbers = ",".join(str(s.number) for s in sets)
    return "\n".join([
        "",
        f"Written by: ukf-orientation calibrate {args.data_root} --sets {numbers} "
        f"-o {args.output}",
        f"Fitted on these {len(sets)} recordings (IMU + Vicon, under {args.data_root}):",
        *[f"  set {s.number}: {rel(s.imu_path)} + {rel(s.vicon_path)}" for s in sets],
        "fitted_on: each recording's fingerprint (of its stamps and counts); `evaluate`",
        "marks the scores of these recordings in-sample, whatever their files are called.",
        ""])


def run(args: argparse.Namespace) -> int:
    from ..core.data.calibration_fit import fit_calibration_report

    check_outputs(args, [output(args.output, "calibration YAML", "calibration")],
                  reads=[args.data_root])
    sets = vicon_sets(args.data_root, args.sets)
    fit = fit_calibration_report([(s.imu(), s.vicon()) for s in sets])
    fit.calibration.save(args.output, header=file_header(args, sets))
    print(format_report(fit))
    print(f"wrote {args.output}")
    return 0
