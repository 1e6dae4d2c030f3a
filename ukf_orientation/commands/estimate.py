"""``ukf-orientation estimate INPUT -o est.csv``: run the filter over one recording.

``INPUT`` is an ESE650 ``imuRawN.mat`` (raw counts, calibrated here; the ``ese650``
profile by default, and the calibration it names: the board's
``config/ese650_calibration.yaml`` with the gyro bias re-measured over the recording's rest;
``--calibration datasheet`` for the datasheet scales) or a rosbag2 bag (mcap or sqlite3) holding ``sensor_msgs/msg/Imu``
(SI units as REP 145 says, stamps from the message headers, the ``-1`` covariance markers
honoured; the generic defaults unless ``--profile`` names one). A bag's
``sensor_msgs/msg/MagneticField`` topic, when it has one (``--mag-topic``; ``--no-mag``
ignores it), is used as the ukf node uses ``imu/mag``: the heading is then absolute (ENU,
magnetic north along +y).

``INPUT`` may also be a data root (``imu/``, ``cam/``, ... folders) with ``--set N``: the
set's ``imuRawN.mat``, and when the set has camera frames (``cam/camN.mat``) the camera in
the loop, as ``run`` fuses it (:mod:`ukf_orientation.core.fusion`: each frame registered
to the panorama composed so far and fused as a rotation at its stamp); ``--no-camera``
for the IMU alone (then the same bytes as ``estimate imu/imuRawN.mat``).

Writes a CSV with the header ``stamp,qx,qy,qz,qw``: one row per IMU sample (message),
``stamp`` the recording's own seconds (nine decimals: exact to the nanosecond), the body→world orientation in ROS order
x, y, z, w (``%.9f``). ``--covariance`` adds the nine columns ``cov_xx ... cov_zz`` (row
major): the 3×3 covariance of the orientation error as a rotation vector about the world
axes, rad² (``%.9f``), as ``sensor_msgs/Imu`` carries it.

``--smooth``: the offline estimate (:mod:`ukf_orientation.core.filter.smoother`: the
forward filter, the same filter backward in time, the two fused per sample); without it
the causal one, as the ukf node publishes it.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from ._common import (
    CommandError, add_filter_args, add_force_arg, add_mag_args, add_smooth_arg,
    add_stamp_args, bag_mag,
    bag_mag_topic, bag_params,
    calibration_for, calibration_path, chosen_calibration,
    check_outputs, estimate_stream, filter_notes, load_params, output,
    profile_file, profile_for, run_filter, stamp_policy,
)
from ._orientation_csv import COV_HEADER, CSV_HEADER  # (COV_HEADER: with --covariance)


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "estimate", help="estimate the orientation of one IMU recording or bag",
        description="Run the orientation UKF over an imuRawN.mat recording or a rosbag2 bag "
                    "of sensor_msgs/Imu and write the orientations as CSV "
                    "(stamp,qx,qy,qz,qw; body->world, ROS order).")
    p.add_argument("input", metavar="IMU.mat|BAG|DATA_ROOT", type=Path,
                   help="raw IMU recording (imuRawN.mat), a rosbag2 bag (folder), or a data "
                        "root (imu/, cam/ folders) with --set")
    p.add_argument("--set", type=int, default=None, metavar="N",
                   help="with a data root: the set (its camera frames, when it has them, "
                        "are fused as run fuses them)")
    p.add_argument("--no-camera", action="store_true",
                   help="with a data root: the IMU alone, even where the set has a camera")
    p.add_argument("--topic", metavar="TOPIC",
                   help="with a bag: the sensor_msgs/msg/Imu topic (default: the bag's only "
                        "or first Imu topic)")
    add_mag_args(p)
    add_filter_args(p)
    add_stamp_args(p)
    add_smooth_arg(p)
    p.add_argument("--covariance", action="store_true",
                   help="add the orientation covariance columns cov_xx..cov_zz (3x3, row "
                        "major, rad^2, rotation vector about the world axes; the smoothed "
                        "one with --smooth)")
    p.add_argument("-o", "--output", metavar="est.csv", type=Path, required=True,
                   help="CSV file to write")
    add_force_arg(p)
    return p


def write_csv(path: Path, ts=None, q_wxyz=None, *, ns=None, cov=None) -> None:
    """Write ``stamp,qx,qy,qz,qw`` rows (quaternions given scalar-first). Stamps: ``ns``
    (integer nanoseconds, exact) or ``ts`` (float seconds, rounded to the nanosecond);
    written with nine decimals. ``cov`` ``(N, 3, 3)`` rad²: nine more columns
    (:data:`COV_HEADER`)."""
    import numpy as np

    from ..core import quaternion as quat
    from ..core.atomic import atomic_open
    from ..core.text_rows import format_row, format_rows
    from ..core.timestamps import seconds_to_nanoseconds, seconds_to_nanoseconds_array

    xyzw = quat.to_xyzw(q_wxyz)
    header = CSV_HEADER
    if cov is not None:
        xyzw = np.concatenate([xyzw, np.asarray(cov, dtype=np.float64).reshape(-1, 9)], axis=1)
        header = COV_HEADER
    try:
        if ns is None:
            ns = seconds_to_nanoseconds_array(ts)
        # All rows at once, the same text as f"{format_nanoseconds(n)},{x:.9f},...\n" each.
        text = format_rows(np.asarray(ns, dtype=np.int64), xyzw)
    except OverflowError:       # stamps past int64 nanoseconds (2262): row by row
        if ns is None:
            ns = [seconds_to_nanoseconds(t) for t in np.asarray(ts, dtype=np.float64)]
        text = "".join(format_row(n, row) for n, row in zip(ns, xyzw.tolist()))
    with atomic_open(path, "w", newline="") as fh:
        fh.write(header + "\n")
        fh.write(text)


def is_bag(path: Path) -> bool:
    """A rosbag2 bag is a folder (with metadata.yaml); a recording is a file."""
    return Path(path).is_dir() and not is_data_root(path)


def is_data_root(path: Path) -> bool:
    """A data root is a folder with an ``imu/`` folder (and no bag's metadata.yaml)."""
    p = Path(path)
    return (p / "imu").is_dir() and not (p / "metadata.yaml").is_file()


def estimate_bag(bag: Path, args: argparse.Namespace, *, truth: bool = False,
                 covariance: bool = False):
    """``(stream, orientations, counters, params, resets, mag)`` for a bag input (``mag``:
    the :class:`~ukf_orientation.bags.streams.MagStream` used, or None); with ``truth``
    also the ground truth (``args.truth_topic``, :func:`~ukf_orientation.bags.streams.
    read_orientations`) read in the same pass. The bag is opened and read once. The
    filter sees the header stamps relative to the first one, from integer nanoseconds
    (float seconds at the ROS epoch have only 0.24 µs steps), and starts over where the ukf
    node would (``resets``: ``[(index, why), ...]``, :func:`estimate_stream`). Smoothed
    with ``args.smooth``; with ``covariance`` the ``(N, 3, 3)`` covariances come last."""
    from ..bags import open_bag
    from ..bags.streams import IMU_TYPE, ORIENTATION_TYPES, pick_topic, read_streams

    if args.calibration is not None:
        raise CommandError("--calibration applies to raw .mat recordings; a bag's "
                           "sensor_msgs/Imu is already in SI units")
    profile = profile_for(args, mat=False)
    params = bag_params(args, profile)
    policy = stamp_policy(args, profile)
    with open_bag(bag) as opened:
        truth_name = (pick_topic(opened, ORIENTATION_TYPES, args.truth_topic,
                                 "ground-truth orientation") if truth else None)
        imu_name = pick_topic(opened, (IMU_TYPE,), args.topic, "IMU")
        got = read_streams(opened, imu=imu_name, mag=bag_mag_topic(opened, args),
                           truth=truth_name)
    stream = got.imu
    mag, extra = None, {}
    if got.mag is not None:
        mag, mag_ts = bag_mag(got.mag, args, int(stream.ns[0]))
        import numpy as np

        # Where each magnetometer message sits among the IMU's in the bag (log times):
        # the filter it goes to across a reset, as the node receives them.
        mag_pos = np.searchsorted(stream.log_ns, mag.log_ns, side="right")
        extra = dict(mag=mag.field, mag_ts=mag_ts, mag_pos=mag_pos,
                     mag_source=f"{Path(bag).name} {mag.topic}")
    q, counters, resets, *cov = estimate_stream(
        stream.relative_ts, stream.accel, stream.gyro, stream.gyro_valid, params,
        accel_valid=stream.accel_valid, policy=policy,
        source=f"{Path(bag).name} {stream.topic}", smooth=bool(getattr(args, "smooth", False)),
        covariance=covariance, **extra)
    out = (stream, q, counters, params, resets, mag) + ((got.truth,) if truth else ())
    return out + tuple(cov)


def run(args: argparse.Namespace) -> int:
    from ..core.data.datasets import load_imu

    mat = not is_bag(args.input)
    check_outputs(args, [output(args.output, "CSV file", "orientations")],
                  reads=[args.input, args.params, args.mag_calibration,
                         calibration_path(args, profile_for(args, mat=True)) if mat
                         else args.calibration, profile_file(args, mat=mat)])
    if is_data_root(args.input):
        return _estimate_set(args)
    if args.set is not None or args.no_camera:
        raise CommandError("--set and --no-camera apply to a data root (a folder with "
                           "imu/ and cam/); give the data root, or drop them")
    if is_bag(args.input):
        stream, q, counters, params, resets, mag, *cov = estimate_bag(
            args.input, args, covariance=args.covariance)
        write_csv(args.output, q_wxyz=q, ns=stream.ns, cov=cov[0] if cov else None)
        with_mag = f" + {mag.topic}" if mag is not None else ""
        print(f"{args.output}: {len(stream)} orientations "
              f"({(stream.ns[-1] - stream.ns[0]) / 1e9:.1f} s) from {args.input.name} "
              f"{stream.topic}{with_mag}{_smoothed(args)}"
              f"{filter_notes(counters, params, resets, stream.ts)}")
        return 0
    if args.input.suffix in (".mcap", ".db3"):
        raise CommandError(f"{args.input}: is a bag's storage file; give the bag's folder "
                           f"(the one with metadata.yaml)")
    if args.topic is not None:
        raise CommandError("--topic applies to bags; an imuRawN.mat has one IMU stream")
    if args.mag_topic is not None or args.no_mag or args.mag_calibration is not None:
        raise CommandError("--mag-topic, --no-mag and --mag-calibration apply to bags; an "
                           "imuRawN.mat has no "
                           "magnetometer")
    profile = profile_for(args, mat=True)
    params = load_params(args.params, profile)
    policy = stamp_policy(args, profile)
    cal_file = chosen_calibration(args, profile)
    imu = load_imu(args.input)
    cal = calibration_for(imu, cal_file, args.rest_bias)
    q, counters, *cov = run_filter(imu, cal, params, return_counters=True, policy=policy,
                                   smooth=args.smooth, covariance=args.covariance)
    write_csv(args.output, imu.ts, q, cov=cov[0] if cov else None)
    print(f"{args.output}: {len(imu)} orientations ({imu.ts[-1] - imu.ts[0]:.1f} s) "
          f"from {args.input.name}{_smoothed(args)}; calibration: {cal.source}"
          f"{filter_notes(counters, params)}")
    return 0


def _smoothed(args: argparse.Namespace) -> str:
    """The summary line's word for ``--smooth``."""
    return " (smoothed: forward and backward)" if args.smooth else ""


def _estimate_set(args: argparse.Namespace) -> int:
    """``estimate DATA_ROOT --set N``: the set's IMU, with its camera in the loop when it
    has one (and not ``--no-camera``)."""
    from ..core.data.datasets import DatasetError, get_set
    from ..core.filter.ukf import params_for

    if args.set is None:
        raise CommandError(f"{args.input} is a data root: name the set with --set N")
    if args.topic is not None or args.mag_topic is not None or args.no_mag \
            or args.mag_calibration is not None:
        raise CommandError("--topic, --mag-topic, --no-mag and --mag-calibration apply to "
                           "bags; a data root's sets have no magnetometer")
    try:
        ds = get_set(args.input, args.set)
        imu = ds.imu()
    except DatasetError as exc:
        raise CommandError(str(exc)) from None
    profile = profile_for(args, mat=True)
    params = load_params(args.params, profile)
    policy = stamp_policy(args, profile)
    cal = calibration_for(imu, chosen_calibration(args, profile), args.rest_bias)
    cov = None
    if args.no_camera or not ds.has_camera:
        q, counters, *cov = run_filter(imu, cal, params, return_counters=True, policy=policy,
                                       smooth=args.smooth, covariance=args.covariance)
        cov = cov[0] if cov else None
        note = "" if not ds.has_camera else "; camera not used (--no-camera)"
    else:
        from ..core.fusion import estimate_with_camera
        from ..core.panorama.projection import PinholeCamera

        cam = ds.camera()
        accel, gyro, frozen = cal.apply(imu.counts)
        h, w = cam.frames.shape[1:3]
        fparams = params_for(params, cal)
        res = estimate_with_camera(imu.ts, accel, gyro, ~frozen, fparams, cam.ts, cam.frames,
                                   PinholeCamera.from_fov(w, h, 60.0),
                                   covariance=args.smooth or args.covariance)
        q, counters, cov = res.q, res.filter_counters, res.cov
        if args.smooth:     # the camera in the forward pass, the IMU alone backward
            from ..core.filter.smoother import smooth_forward

            sm = smooth_forward(imu.ts, accel, gyro, ~frozen, fparams, q, cov, counters)
            q, cov = sm.q, sm.cov
        if not args.covariance:
            cov = None
        c = res.counters
        note = (f"; camera: {len(cam.ts)} frames, {res.registration.get('refined', 0)} "
                f"registered, {c.get('used', 0)} fused, {c.get('rejected', 0)} rejected")
    write_csv(args.output, imu.ts, q, cov=cov)
    print(f"{args.output}: {len(imu)} orientations ({imu.ts[-1] - imu.ts[0]:.1f} s) "
          f"from {args.input.name} set {args.set}{_smoothed(args)}; calibration: "
          f"{cal.source}{note}"
          f"{filter_notes(counters, params)}")
    return 0
