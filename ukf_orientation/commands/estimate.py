"""``ukf-orientation estimate IMU.mat -o est.csv``: run the filter over one recording.

Writes a CSV with the header ``stamp,qx,qy,qz,qw``: one row per IMU sample, ``stamp`` the
recording's own seconds (``%.6f``), the body→world orientation in ROS order x, y, z, w
(``%.9f``).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from ._common import (
    add_filter_args, calibration_for, check_output, filter_notes, load_calibration, load_params,
    run_filter,
)

CSV_HEADER = "stamp,qx,qy,qz,qw"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "estimate", help="estimate the orientation of one IMU recording",
        description="Run the orientation UKF over an imuRawN.mat recording and write the "
                    "orientations as CSV (stamp,qx,qy,qz,qw; body->world, ROS order).")
    p.add_argument("imu", metavar="IMU.mat", type=Path, help="raw IMU recording (imuRawN.mat)")
    add_filter_args(p)
    p.add_argument("-o", "--output", metavar="est.csv", type=Path, required=True,
                   help="CSV file to write")
    return p


def write_csv(path: Path, ts, q_wxyz) -> None:
    """Write ``stamp,qx,qy,qz,qw`` rows (quaternions given scalar-first)."""
    import numpy as np

    from ..core import quaternion as quat

    rows = np.column_stack([np.asarray(ts, dtype=np.float64), quat.to_xyzw(q_wxyz)])
    with open(path, "w", newline="") as fh:
        np.savetxt(fh, rows, fmt=["%.6f"] + ["%.9f"] * 4, delimiter=",",
                   header=CSV_HEADER, comments="")


def run(args: argparse.Namespace) -> int:
    from ..core.datasets import load_imu

    check_output(args.output, "CSV file")
    params = load_params(args.params)
    cal_file = load_calibration(args.calibration)
    imu = load_imu(args.imu)
    cal = calibration_for(imu, cal_file, args.rest_bias)
    q, counters = run_filter(imu, cal, params, return_counters=True)
    write_csv(args.output, imu.ts, q)
    print(f"{args.output}: {len(imu)} orientations ({imu.ts[-1] - imu.ts[0]:.1f} s) "
          f"from {args.imu.name}; calibration: {cal.source}{filter_notes(counters, params)}")
    return 0
