"""One output policy for every command and node (issue 19, "data destroyed"): an output
is never an input, never another output of the same run, never replaced through a link;
nothing replaces a file the package did not write unless the user says so (``--force``,
the stitcher's ``overwrite``); every writer writes under a temporary name of its own.

Real files, the real command line in-process, real rclpy nodes on a fresh context.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import pytest


def digest(path: Path) -> str:
    return hashlib.md5(path.read_bytes()).hexdigest()


# ---- temporary names: one per writer -------------------------------------------------------

def test_two_writers_of_one_path_both_finish(tmp_path):
    """Every writer used the temporary name ``.NAME.partial.EXT``: the second writer's
    rename took the first one's file away and the first failed with "No such file or
    directory" (two stitchers on one output_path lost an 83-frame panorama). Each writer
    now has its own; both complete, the last rename wins, nothing is left behind."""
    from ukf_orientation.core.atomic import atomic_open, atomic_path

    target = tmp_path / "panorama.png"
    with atomic_path(target) as first:
        first.write_bytes(b"first writer, 83 frames")
        with atomic_open(target, "wb") as second:       # another writer, same target
            second.write(b"second writer")
        assert first.read_bytes() == b"first writer, 83 frames"   # untouched by the other
    assert target.read_bytes() == b"first writer, 83 frames"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["panorama.png"]
    # An error in one writer removes only its own temporary file.
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"half")
            with atomic_open(target, "wb") as other:
                other.write(b"whole")
            raise RuntimeError("the first writer fails")
    assert target.read_bytes() == b"whole"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["panorama.png"]
