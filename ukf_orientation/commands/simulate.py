"""``ukf-orientation simulate OUT_ROOT``: write a simulated ESE650-style data set.

Writes ``OUT_ROOT/imu/imuRawS.mat``, ``OUT_ROOT/vicon/viconRotS.mat``,
``OUT_ROOT/cam/camS.mat`` (unless ``--no-camera``), ``OUT_ROOT/texture.png`` (the world the
camera saw, full resolution) and ``OUT_ROOT/truth/simS.json`` + ``truth/calibS.yaml``
(what was simulated, and the true calibration in the ``calibrate`` format).

* default: the built-in motion (rest, then yaw sweeps at several elevations with wobble),
  ``--duration`` seconds;
* ``--from-vicon viconRotN.mat``: the IMU, Vicon and camera follow that recorded track;
* ``--from-vicon viconRotN.mat --camera-only``: only a camera file, rendered from the
  track over the recording's own time span, for a *real* IMU set. OUT_ROOT then also gets
  copies of that set's ``imuRawN.mat`` and ``viconRotN.mat``, so ``run OUT_ROOT --set N``
  and ``stitch`` see a complete set (the real data root is never written to).

The same arguments and ``--seed`` give the same files. The sets under one OUT_ROOT share
one world (``texture.png``); a different ``--texture`` needs another root.
"""
from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

from ._common import CommandError

__all__ = ["add_parser", "run", "texture_size"]

#: ``core.sim.texture.WORLDS``, named here so that parsing imports no numpy (a test holds
#: them equal).
WORLDS = ("horizon", "circles")


def texture_size(text: str) -> tuple[int, int]:
    """argparse type of ``--texture-size``: ``"4096x2048"`` → ``(4096, 2048)``."""
    parts = text.lower().replace("×", "x").split("x")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected WIDTHxHEIGHT in pixels such as 4096x2048, got {text!r}") from None
    if not (16 <= w <= 16384 and 8 <= h <= 16384):
        raise argparse.ArgumentTypeError(
            f"texture width must be in [16, 16384] and height in [8, 16384], got {text!r}")
    return w, h


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "simulate", help="write a simulated data set (IMU, Vicon, camera) in the ESE650 layout",
        description=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("out_root", metavar="OUT_ROOT", type=Path,
                   help="data root to write (imu/, vicon/, cam/ folders; created)")
    p.add_argument("--set", type=int, default=None, metavar="S",
                   help="set number S of the files (default: N of --from-vicon viconRotN.mat, "
                        "else 1)")
    p.add_argument("--seed", type=int, default=None, metavar="K",
                   help="random seed of the motion, the sensor and the clocks (default: the "
                        "set number)")
    p.add_argument("--duration", type=float, default=None, metavar="SEC",
                   help="length of the set in seconds (default 60; with --from-vicon the "
                        "whole track, or its first SEC seconds)")
    p.add_argument("--rest", type=float, default=4.0, metavar="SEC",
                   help="initial rest of the built-in motion (default 4 s)")
    p.add_argument("--from-vicon", type=Path, default=None, metavar="FILE",
                   help="follow this recorded viconRotN.mat track instead of the built-in motion")
    p.add_argument("--camera-only", action="store_true",
                   help="with --from-vicon: write only cam/camN.mat (plus copies of the real "
                        "set's IMU and Vicon files) for a real recording")
    p.add_argument("--no-camera", action="store_true", help="no camera file (IMU and Vicon only)")
    p.add_argument("--texture", type=Path, default=None, metavar="IMG",
                   help="equirectangular image the camera sees (any format OpenCV reads; "
                        "resized to 2:1 if needed). Default: the procedural world")
    p.add_argument("--texture-size", type=texture_size, default=None, metavar="WxH",
                   help="size of the procedural world (default 4096x2048; without --texture, "
                        "--texture-size, --world and --texture-seed an OUT_ROOT that already "
                        "has a texture.png keeps it)")
    p.add_argument("--world", choices=WORLDS, default=None,
                   help="which procedural world: 'horizon' (sky, ground and structures on the "
                        "horizon; the default) or 'circles' (colour regions strewn with discs "
                        "and rings, the default before)")
    p.add_argument("--texture-seed", type=int, default=None, metavar="K",
                   help="seed of the procedural world (default 0; independent of --seed so "
                        "the sets of one root see the same world)")
    p.add_argument("--fault", action="store_true",
                   help="freeze the gyro (all three channels stuck, 1-3 s) once while moving")
    p.add_argument("--fault-at", type=float, default=None, metavar="SEC",
                   help="start the gyro freeze SEC seconds after the start (implies --fault)")
    p.add_argument("--fault-length", type=float, default=None, metavar="SEC",
                   help="length of the gyro freeze (default: random, 1-3 s)")
    p.add_argument("--fps", type=float, default=15.0, metavar="F",
                   help="camera frame rate (default 15)")
    p.add_argument("--blur", type=float, default=0.0, metavar="SEC",
                   help="motion blur: each frame is exposed for SEC seconds centred on its "
                        "stamp (the mean of renders along the true motion; at most 1/fps; "
                        "default 0, sharp frames)")
    p.add_argument("--exposure", type=float, default=0.0, metavar="STOPS",
                   help="exposure changes: a per-frame gain within 2^-STOPS..2^STOPS that "
                        "steps to a new random level every 0.5-2 s, like an auto-exposure "
                        "(0-3; default 0, gain 1; drawn from --seed)")
    p.add_argument("--force", action="store_true",
                   help="replace set S when OUT_ROOT already holds a *simulated* set S "
                        "(a recorded set is never replaced)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    return p


def _refuse_existing_set(root: Path, number: int, force: bool, camera_only: bool) -> None:
    """Set ``number`` already under ``root``: refused (a recorded one always; a simulated
    one, which has ``truth/simN.json``, unless ``force``)."""
    names = ([f"cam/cam{number}.mat"] if camera_only else
             [f"imu/imuRaw{number}.mat", f"vicon/viconRot{number}.mat", f"cam/cam{number}.mat"])
    present = [n for n in names if (root / n).exists()]
    if camera_only and (root / f"imu/imuRaw{number}.mat").exists():
        present.append(f"imu/imuRaw{number}.mat")
    if not present:
        return
    simulated = (root / "truth" / f"sim{number}.json").is_file()
    where = ", ".join(str(root / n) for n in present)
    if not simulated:
        raise CommandError(f"{where}: set {number} is already there and was not made by "
                           f"the simulator (no truth/sim{number}.json); it is never "
                           f"replaced: choose another --set or OUT_ROOT")
    if not force:
        raise CommandError(f"{where}: simulated set {number} is already there; --force "
                           f"replaces it, or choose another --set or OUT_ROOT")


def _check(args: argparse.Namespace) -> None:
    if args.camera_only and args.from_vicon is None:
        raise CommandError("--camera-only renders a camera for a recorded track: give "
                           "--from-vicon viconRotN.mat")
    if args.camera_only and args.no_camera:
        raise CommandError("--camera-only and --no-camera exclude each other")
    if args.camera_only and (args.fault or args.fault_at is not None
                             or args.fault_length is not None):
        raise CommandError("--camera-only writes no IMU file: drop --fault/--fault-at/--fault-length")
    if args.camera_only and args.duration is not None:
        raise CommandError("--camera-only covers the whole recording: drop --duration")
    if args.no_camera and (args.texture is not None or args.texture_size is not None
                           or args.world is not None):
        raise CommandError("--texture/--texture-size/--world have no effect with --no-camera")
    if args.texture is not None and args.texture_size is not None:
        raise CommandError("give either --texture IMG or --texture-size WxH, not both")
    if args.texture is not None and args.world is not None:
        raise CommandError("give either --texture IMG or --world NAME, not both")
    for name in ("set", "seed", "texture_seed"):
        v = getattr(args, name)
        if v is not None and v < 0:
            raise CommandError(f"--{name.replace('_', '-')} must be >= 0, got {v}")
    if not (0.1 <= args.fps <= 120.0):
        raise CommandError(f"--fps must be in [0.1, 120], got {args.fps:g}")
    if not (0.0 <= args.blur <= 1.0 / args.fps):
        raise CommandError(f"--blur (exposure time) must be in [0, 1/fps = {1.0 / args.fps:.4g}] "
                           f"s, got {args.blur:g}")
    from ..core.sim.simulate import MAX_EXPOSURE_STOPS

    if not (0.0 <= args.exposure <= MAX_EXPOSURE_STOPS):
        raise CommandError(f"--exposure must be in [0, {MAX_EXPOSURE_STOPS:g}] stops, got "
                           f"{args.exposure:g}")
    if args.no_camera and (args.blur or args.exposure):
        raise CommandError("--blur/--exposure have no effect with --no-camera")
    if args.duration is not None and not (1.0 <= args.duration <= 3600.0):
        raise CommandError(f"--duration must be in [1, 3600] s, got {args.duration:g}")
    if args.out_root.exists() and not args.out_root.is_dir():
        raise CommandError(f"{args.out_root}: exists and is not a folder")
    if args.from_vicon is not None and not args.from_vicon.is_file():
        raise CommandError(f"{args.from_vicon}: no such Vicon file")
    if args.texture is not None and not args.texture.is_file():
        raise CommandError(f"{args.texture}: no such image file")


def run(args: argparse.Namespace) -> int:
    from ..core.sim import simulate as sim_core
    from ..core.sim.texture import DEFAULT_SIZE, DEFAULT_WORLD, load_texture, procedural_texture

    _check(args)
    t_start = time.monotonic()

    def say(msg: str) -> None:
        if not args.quiet:
            print(f"[{time.monotonic() - t_start:5.1f} s] {msg}", flush=True)

    number = args.set
    if number is None:
        number = (sim_core.set_number_of(args.from_vicon) if args.from_vicon else None) or 1
    seed = number if args.seed is None else args.seed
    _refuse_existing_set(args.out_root, number, args.force, args.camera_only)

    # Everything that can be wrong with the request fails here, before the texture and
    # the rendering take their seconds.
    config = trajectory = None
    if not args.camera_only:
        if args.from_vicon is not None:
            trajectory = sim_core.from_vicon(args.from_vicon, seed=seed)
        duration = args.duration if args.duration is not None else (
            trajectory.duration if trajectory is not None else 60.0)
        config = sim_core.SimulationConfig(
            duration=duration, seed=seed, rest=args.rest,
            fault=args.fault or args.fault_at is not None, fault_start=args.fault_at,
            fault_length=args.fault_length, camera=not args.no_camera, fps=args.fps,
            blur=args.blur, exposure_stops=args.exposure)
        sim_core.check_config(config, trajectory)

    texture = None
    existing = args.out_root / "texture.png"
    reuse = (args.texture is None and args.texture_size is None and args.texture_seed is None
             and args.world is None and existing.is_file())
    if not args.no_camera:
        if reuse:
            texture = load_texture(existing)
            say(f"texture: reusing {existing} ({texture.shape[1]}x{texture.shape[0]}; the "
                f"sets of one root share one world)")
        elif args.texture is not None:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                texture = load_texture(args.texture)
            for w in caught:
                print(f"ukf-orientation: warning: {w.message}", file=sys.stderr)
            say(f"texture: {args.texture} ({texture.shape[1]}x{texture.shape[0]})")
        else:
            w, h = args.texture_size or DEFAULT_SIZE
            tseed = args.texture_seed or 0
            world = args.world or DEFAULT_WORLD
            texture = procedural_texture(w, h, tseed, world=world)
            say(f"texture: procedural {world} world {w}x{h}, seed {tseed}")
        if existing.is_file():
            sim_core.write_texture(args.out_root, texture)   # raises if another world is there

    if args.camera_only:
        paths = sim_core.write_camera_only(args.out_root, number, args.from_vicon, texture,
                                           fps=args.fps, seed=seed, blur=args.blur,
                                           exposure_stops=args.exposure, progress=say)
    else:
        sim = sim_core.simulate(config, trajectory=trajectory, texture=texture, progress=say)
        paths = sim_core.write_set(args.out_root, number, sim, progress=say)
        if sim.fault is not None:
            t0 = sim.imu_ts[0]
            say(f"gyro frozen from {sim.fault[0] - t0:.2f} s to {sim.fault[1] - t0:.2f} s")
    for p in paths:
        size = p.stat().st_size
        print(f"wrote {p} ({size / 1e6:.1f} MB)" if size > 1e6 else f"wrote {p}")
    say(f"done: set {number} (seed {seed}); try: ukf-orientation run {args.out_root} "
        f"--set {number} --out OUT_DIR")
    return 0
