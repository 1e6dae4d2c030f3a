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
                   help="the sensor_msgs/msg/MagneticField topic (default: the only one; "
                        "needed when the bag has several)")
    p.add_argument("-o", "--output", metavar="mag.yaml", type=Path, required=True,
                   help="magnetometer calibration YAML to write")
    add_force_arg(p)
    return p


def _refuse_other_units(bag: Path, stream) -> None:
    """A field whose median norm is the Earth's in µT, gauss or mG, not in tesla (a driver
    that ignores REP 145): refused in one line before the fit, since every reader refuses
    the calibration it would give (``mag_bias`` above 0.01 T), as the ukf node warns about
    the same readings (:func:`~ukf_orientation.core.filter.input_checks.mag_norm_unit`)."""
    import numpy as np

    from ..core.filter.input_checks import mag_norm_text, mag_norm_unit

    norms = np.linalg.norm(stream.field, axis=1)
    norms = norms[np.isfinite(norms)]
    if norms.size == 0:
        return
    median = float(np.median(norms))
    unit = mag_norm_unit(median)
    if unit is not None:
        raise CommandError(f"{bag.name} {stream.topic}: {mag_norm_text(median)}: is it in "
                           f"{unit}? sensor_msgs/MagneticField is in tesla (REP 145) and a "
                           f"calibration fitted to these readings would be refused by every "
                           f"reader (mag_bias in T); record the field in tesla")


def _check_fitted_norm(bag: Path, topic: str, norm: float) -> None:
    """One warning when the calibrated field's norm is not the Earth's (a field disturbed
    near steel or magnets during the rotation); the calibration is still written."""
    import sys

    from ..core.filter.input_checks import mag_norm_text, mag_norm_unit, mag_norm_problem

    if mag_norm_problem(norm) is not None and mag_norm_unit(norm) is None:
        print(f"ukf-orientation: warning: {bag.name} {topic}: after calibration "
              f"{mag_norm_text(norm)}: a field disturbed near steel or magnets, or not in "
              f"tesla; the calibration is written, check it", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..bags.streams import read_mag
    from ..core.data.mag_calibration import fit_mag_calibration

    if not (args.bag / "metadata.yaml").is_file():
        raise CommandError(f"{args.bag}: not a rosbag2 bag (no metadata.yaml)")
    check_outputs(args, [output(args.output, "magnetometer calibration YAML",
                                "magnetometer calibration")], reads=[args.bag])
    stream = read_mag(args.bag, args.mag_topic)
    _refuse_other_units(args.bag, stream)
    cal = fit_mag_calibration(stream.field, source=f"{args.bag.name} {stream.topic}")
    _check_fitted_norm(args.bag, stream.topic, cal.field_norm)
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
