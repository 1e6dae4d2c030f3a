"""``OrientationRecorder``: the ``orientation`` topic → CSV, the recorder of
``ukf-orientation run`` (an in-process node; no console script of its own).

Columns ``stamp,qx,qy,qz,qw`` (stamp in seconds with nine decimals, exact, quaternion
``%.9f``, ROS order, body→world), the same as the ``estimate`` command writes. The file is
written under a partial name of its own (``.orientation.XXXXXXXX.partial.csv``) as messages
come (memory stays bounded) and gets its name only
from :meth:`OrientationRecorder.finish`, so an interrupted run never leaves a CSV that
looks whole; :meth:`~OrientationRecorder.finish` checks the output policy again then (a
file someone put there during the run is not replaced).
"""
from __future__ import annotations

import os
from pathlib import Path

import rclpy.node
from geometry_msgs.msg import QuaternionStamped

from ..conversions.stamp import stamp_to_nanoseconds
from ..core.atomic import partial_path
from ..core.timestamps import format_nanoseconds
from ._common import create_input, declare_table, qos_profile, warn_unknown_parameters

__all__ = ["OrientationRecorder", "CSV_HEADER", "csv_row", "ORIENTATION_RECORDER_PARAMETERS"]

CSV_HEADER = "stamp,qx,qy,qz,qw\n"

#: name → (default, description, (lo, hi) or None). All read-only.
ORIENTATION_RECORDER_PARAMETERS = {
    "path": ("orientation.csv", "CSV file to write", None),
    "qos_depth": (0, "history depth of the subscription (RELIABLE); 0: KEEP_ALL",
                  (0, 100000)),
}


def csv_row(ns: int, x: float, y: float, z: float, w: float) -> str:
    """One CSV line (with newline) in the ``estimate`` format; ``ns``: the stamp in integer
    nanoseconds, written exactly."""
    return f"{format_nanoseconds(ns)},{x:.9f},{y:.9f},{z:.9f},{w:.9f}\n"


class OrientationRecorder(rclpy.node.Node):
    """Appends every received ``orientation`` message to ``path`` (written as it comes, so
    memory stays bounded); ``count`` messages so far; ``close()`` flushes the file.
    ``path`` given here is the default of the ``path`` parameter."""

    def __init__(self, path: str | Path | None = None, **kwargs):
        super().__init__("orientation_recorder", **kwargs)
        table = dict(ORIENTATION_RECORDER_PARAMETERS)
        if path is not None:
            table["path"] = (str(path), *table["path"][1:])
        p = declare_table(self, table, read_only=True)
        warn_unknown_parameters(self)
        self.path = Path(p["path"])
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.partial_path = partial_path(self.path)    # this recorder's own
        self._file = self.partial_path.open("w", encoding="utf-8", newline="")
        self._file.write(CSV_HEADER)
        self.count = 0
        self.sub = create_input(self, QuaternionStamped, "orientation", self._on_orientation,
                                qos_profile(int(p["qos_depth"])))

    def _on_orientation(self, msg: QuaternionStamped) -> None:
        q = msg.quaternion
        self._file.write(csv_row(stamp_to_nanoseconds(msg.header.stamp), q.x, q.y, q.z, q.w))
        self.count += 1

    def close(self) -> None:
        """Close the file, leaving it under its partial name (the run did not complete)."""
        if not self._file.closed:
            self._file.close()

    def finish(self, force: bool = False) -> str | None:
        """Close the file and give it its name: the recording is complete. The output
        policy (:func:`~ukf_orientation.core.outputs.output_problem`) is checked again
        here, at write time: a file that appeared at ``path`` during the run and that the
        package did not write as orientations (or a link) is not replaced (unless
        ``force``, never through a link); the recording then stays under its partial name
        and the problem is returned (None: renamed)."""
        from ..core.outputs import output_problem

        self.close()
        problem = output_problem(self.path, "orientation CSV", "orientations", force=force)
        if problem is not None:
            return problem
        if self.partial_path.exists():
            os.replace(self.partial_path, self.path)
        return None

    def summary(self) -> str:
        return f"recorder: {self.count} orientations written to {self.path}"

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()
