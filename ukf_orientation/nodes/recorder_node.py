"""The ``orientation_recorder`` node: writes the ``orientation`` topic to a CSV file.

Columns ``stamp,qx,qy,qz,qw`` (stamp in seconds ``%.6f``, quaternion ``%.9f``, ROS order,
body→world), the same as the ``estimate`` command writes. Used by ``ukf-orientation run``.
"""
from __future__ import annotations

from pathlib import Path

import rclpy.node
from geometry_msgs.msg import QuaternionStamped

from ..conversions.stamp import stamp_to_seconds
from ._common import declare, qos_profile, run_node

__all__ = ["OrientationRecorder", "CSV_HEADER", "csv_row", "main"]

CSV_HEADER = "stamp,qx,qy,qz,qw\n"


def csv_row(t: float, x: float, y: float, z: float, w: float) -> str:
    """One CSV line (with newline) in the ``estimate`` format."""
    return f"{t:.6f},{x:.9f},{y:.9f},{z:.9f},{w:.9f}\n"


class OrientationRecorder(rclpy.node.Node):
    """Appends every received ``orientation`` message to ``path`` (written as it comes, so
    memory stays bounded); ``count`` messages so far; ``close()`` flushes the file."""

    def __init__(self, path: str | Path | None = None, **kwargs):
        super().__init__("orientation_recorder", **kwargs)
        path = declare(self, "path", str(path) if path is not None else "orientation.csv",
                       "CSV file to write", read_only=True)
        depth = declare(self, "qos_depth", 0, "history depth of the subscription (RELIABLE); "
                        "0: KEEP_ALL", lo=0, hi=100000, read_only=True)
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("w", encoding="utf-8", newline="")
        self._file.write(CSV_HEADER)
        self.count = 0
        self.sub = self.create_subscription(
            QuaternionStamped, "orientation", self._on_orientation,
            qos_profile(int(depth)))

    def _on_orientation(self, msg: QuaternionStamped) -> None:
        q = msg.quaternion
        self._file.write(csv_row(stamp_to_seconds(msg.header.stamp), q.x, q.y, q.z, q.w))
        self.count += 1

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def summary(self) -> str:
        return f"recorder: {self.count} orientations written to {self.path}"

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def main(args=None) -> int:
    return run_node(OrientationRecorder, args, name="orientation_recorder")


if __name__ == "__main__":
    raise SystemExit(main())
