"""Run the filter of an earlier commit on arrays, for comparisons (development only).

``git archive`` extracts the package at ``commit`` into a temporary folder once; a child
Python process imports it from there and runs its ``core.filter.ukf.estimate`` (``core.ukf`` before) on arrays handed
over as ``.npz`` (so both versions can be measured in one benchmark run).
"""
from __future__ import annotations

import io
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
_CHILD = r"""
import sys, numpy as np
sys.path.insert(0, sys.argv[1])
try:
    from ukf_orientation.core.filter.ukf import estimate
except ModuleNotFoundError:  # before the filter package (issue 10)
    from ukf_orientation.core.ukf import estimate
d = np.load(sys.argv[2], allow_pickle=False)
out = {}
for k in d.files:
    if k.endswith("_ts"):
        name = k[:-3]
        out[name] = estimate(d[k], d[name + "_a"], d[name + "_g"], d[name + "_v"])
np.savez(sys.argv[3], **out)
"""


class Baseline:
    """The filter at ``commit`` (its own defaults)."""

    def __init__(self, commit: str):
        self.commit = commit
        self._dir = tempfile.TemporaryDirectory(prefix=f"ukf_{commit}_")
        data = subprocess.run(["git", "archive", commit, "ukf_orientation"], cwd=REPO,
                              capture_output=True, check=True).stdout
        with tarfile.open(fileobj=io.BytesIO(data)) as tf:
            tf.extractall(self._dir.name)

    def estimate_many(self, runs: dict) -> dict:
        """``{name: (ts, accel, gyro, gyro_valid)}`` → ``{name: (N, 4) quaternions}``."""
        arrays = {}
        for name, (ts, a, g, v) in runs.items():
            arrays.update({f"{name}_ts": ts, f"{name}_a": a, f"{name}_g": g,
                           f"{name}_v": np.asarray(v, dtype=bool)})
        with tempfile.TemporaryDirectory() as tmp:
            src, dst = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
            np.savez(src, **arrays)
            subprocess.run([sys.executable, "-c", _CHILD, self._dir.name, str(src), str(dst)],
                           check=True)
            with np.load(dst) as out:
                return {k: out[k] for k in out.files}

    def close(self) -> None:
        self._dir.cleanup()
