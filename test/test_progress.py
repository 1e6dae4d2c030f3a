"""The commands' progress bar (``commands/_progress.py``: tqdm): drawn on a terminal,
never on a pipe unless asked, and never mixed into stdout. ``convert`` run as the
installed console script, its stderr once a pipe and once a real pseudo-terminal."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import SIM_SET

SCRIPT = Path(sys.executable).with_name("ukf-orientation")


def _convert(sim_root: Path, bag: Path, *extra: str, stderr=subprocess.PIPE):
    if not SCRIPT.is_file():
        pytest.skip("the console script is not installed next to this interpreter")
    return subprocess.run([str(SCRIPT), "convert", str(sim_root), "--set", str(SIM_SET),
                           "-o", str(bag), "--no-camera", *extra],
                          stdout=subprocess.PIPE, stderr=stderr, timeout=120)


def _size(fd: int, columns: int) -> None:
    """Give the pseudo-terminal ``fd`` a window of 24 rows and ``columns`` (a new one has
    none; 0 also tested: the bar then takes 80 columns)."""
    import fcntl
    import struct
    import termios

    fcntl.ioctl(fd, termios.TIOCSWINSZ, struct.pack("HHHH", 24, columns, 0, 0))


def test_no_bar_on_a_pipe(sim_root, tmp_path):
    """stderr a pipe (a log, CI): not a byte of the bar, no carriage return."""
    proc = _convert(sim_root, tmp_path / "b")
    assert proc.returncode == 0, proc.stderr
    assert b"\r" not in proc.stderr and b"converting" not in proc.stderr, proc.stderr
    assert proc.stdout.decode().startswith(f"wrote {tmp_path / 'b'}")


@pytest.mark.parametrize("columns", [100, 0])
def test_the_bar_on_a_terminal_and_when_asked(sim_root, tmp_path, columns):
    """stderr a terminal: tqdm's bar, labelled, ending at 100 % of every message, on
    stderr only; ``--progress`` draws it on a pipe too, ``--no-progress`` never."""
    main, sub = os.openpty()
    _size(sub, columns)
    try:
        proc = _convert(sim_root, tmp_path / "t", stderr=sub)
        os.close(sub)
        sub = -1
        chunks = []
        while True:
            try:
                data = os.read(main, 65536)
            except OSError:          # EIO: the other end is closed and drained
                break
            if not data:
                break
            chunks.append(data)
    finally:
        os.close(main)
        if sub >= 0:
            os.close(sub)
    tty = b"".join(chunks).decode("utf-8", "replace")
    assert proc.returncode == 0, tty
    total = int(proc.stdout.decode().split("/imu/data_raw ")[1].split(",")[0]) + int(
        proc.stdout.decode().split("/ground_truth/orientation ")[1].split()[0])
    assert f"converting set {SIM_SET}" in tty and "100%" in tty, tty
    assert f"{total}/{total}" in tty, tty
    assert "converting" not in proc.stdout.decode()
    forced = _convert(sim_root, tmp_path / "f", "--progress")
    assert forced.returncode == 0 and b"100%" in forced.stderr, forced.stderr
    main, sub = os.openpty()
    try:
        quiet = _convert(sim_root, tmp_path / "q", "--no-progress", stderr=sub)
        os.close(sub)
        sub = -1
        os.set_blocking(main, False)
        try:
            left = os.read(main, 65536)
        except (BlockingIOError, OSError):
            left = b""
    finally:
        os.close(main)
        if sub >= 0:
            os.close(sub)
    assert quiet.returncode == 0 and b"converting" not in left, left
