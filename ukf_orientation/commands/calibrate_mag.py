"""``ukf-orientation calibrate-mag BAG -o mag.yaml``: fit a magnetometer's hard and soft iron.

Reads the bag's ``sensor_msgs/msg/MagneticField`` topic (``--mag-topic``; default its only
or first one), fits an ellipsoid to the readings
(:func:`~ukf_orientation.core.data.mag_calibration.fit_mag_calibration`: refused, in one
line, when the rotation did not cover enough directions), writes the calibration YAML
(``mag_bias`` T, ``mag_soft_iron`` 3×3; the ukf node's ``mag_calibration_file``,
``estimate --mag-calibration``) and prints it with the field's norm before and after.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from ._common import CommandError, add_force_arg, check_outputs, output


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "calibrate-mag", help="fit a magnetometer's hard and soft iron from a bag",
        description="Fit hard and soft iron (an ellipsoid) to a bag's "
                    "sensor_msgs/msg/MagneticField readings, recorded while the sensor "
                    "turned through all orientations, and write the calibration YAML.")
    p.add_argument("bag", metavar="BAG", type=Path, help="a rosbag2 bag (folder)")
    p.add_argument("--mag-topic", metavar="TOPIC",
                   help="the sensor_msgs/msg/MagneticField topic (default: the only/first)")
    p.add_argument("-o", "--output", metavar="mag.yaml", type=Path, required=True,
                   help="magnetometer calibration YAML to write")
    add_force_arg(p)
    return p


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..bags.streams import read_mag
    from ..core.data.mag_calibration import fit_mag_calibration

    if not (args.bag / "metadata.yaml").is_file():
        raise CommandError(f"{args.bag}: not a rosbag2 bag (no metadata.yaml)")
    check_outputs(args, [output(args.output, "magnetometer calibration YAML",
                                "magnetometer calibration")], reads=[args.bag])
    stream = read_mag(args.bag, args.mag_topic)
    cal = fit_mag_calibration(stream.field, source=f"{args.bag.name} {stream.topic}")
    cal.save(args.output)
    raw = np.linalg.norm(stream.field, axis=1)
    fixed = np.linalg.norm(cal.apply(stream.field), axis=1)
    um = 1e6
    print(f"magnetometer calibration from {len(stream)} readings of {args.bag.name} "
          f"{stream.topic}")
    print("mag_bias [µT]: " + ", ".join(f"{b * um:.3f}" for b in cal.bias))
    print("mag_soft_iron:")
    for row in cal.soft_iron:
        print("  " + " ".join(f"{v:9.5f}" for v in row))
    print(f"field norm: {np.mean(raw) * um:.2f} µT ± {np.std(raw) * um:.2f} before, "
          f"{np.mean(fixed) * um:.2f} µT ± {np.std(fixed) * um:.2f} after (residual "
          f"{cal.residual * 100:.2f} %, coverage {cal.coverage:.3f} of 1/3)")
    print(f"wrote {args.output}")
    return 0
