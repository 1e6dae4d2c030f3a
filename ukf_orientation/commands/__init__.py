"""Subcommands of the ``ukf-orientation`` command line, one small module each.

Each module exposes ``add_parser(subparsers) -> argparse.ArgumentParser`` (which adds its
sub-parser) and ``run(args) -> int`` (the exit code). To add a subcommand, add its module
here and its name to :data:`COMMANDS` (the module name; ``add_parser`` names the subcommand,
e.g. module ``pano_eval`` adds ``pano-eval``); :mod:`ukf_orientation.cli` does the rest. Modules
import the heavy dependencies (scipy, matplotlib) inside ``run`` so that ``--help`` stays
fast, and report user errors by raising a
:class:`~ukf_orientation.core.errors.UkfOrientationError` (e.g. :class:`CommandError`).
"""
from ._common import CommandError

#: Subcommand modules, in the order ``--help`` lists them.
COMMANDS: tuple[str, ...] = ("estimate", "evaluate", "calibrate", "calibrate_mag", "run",
                             "simulate", "stitch", "pano_eval", "convert", "bag_info",
                             "bag_reindex")

__all__ = ["COMMANDS", "CommandError"]
