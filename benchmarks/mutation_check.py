#!/usr/bin/env python3
"""Mutation check: do the fast tests catch a broken filter or a broken projection?

Each mutant in :data:`MUTANTS` breaks one thing by small text replacements in a temporary
copy of the checkout (never in the checkout itself); the relevant fast tests then run
against that copy and the script prints which of them failed. A mutant no test catches
("SURVIVED") makes the exit status 1, as does a pattern that is no longer found in the
source (the code moved: update the table) or a baseline copy whose tests do not pass.

The filter mutants change the numpy reference and the numba kernel alike, so the
kernel = reference tests cannot be what catches them (but ``kernel-health``, which breaks
the kernel alone to show that those tests bite). The copy has no ``../shared`` next to it:
the real-data tests skip there, and what catches a mutant is a test on synthetic or
simulated data.

    .venv/bin/python benchmarks/mutation_check.py [--only NAME ...] [--keep]

A run takes ~10 min on the 2-core development machine (the kernel is compiled afresh for
every filter mutant). Figures: docs/testing.md (Mutation check).
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
REF = "ukf_orientation/core/filter/reference.py"
KER = "ukf_orientation/core/filter/kernel.py"
PROJ = "ukf_orientation/core/panorama/projection.py"

FILTER_TESTS = ["test/test_ukf.py", "test/test_simulate.py"]
PROJECTION_TESTS = ["test/test_projection.py", "test/test_panorama.py"]

# name: (what it breaks, [(file, old text, new text), ...], tests to run)
# Every old text must occur exactly once in its file. Short, distinctive lines only.
MUTANTS: dict[str, tuple[str, list[tuple[str, str, str]], list[str]]] = {
    "accel-update": (
        "the accelerometer's (velocity) update ignores its measurement: zero innovation",
        [(REF, "_linear_update(dx, P, _I_V, -xm[6:9],",
          "_linear_update(dx, P, _I_V, dx[_I_V:_I_V + 3],"),
         (KER, "_linear_update(dx, P, _IV, -xm[6], -xm[7], -xm[8],",
          "_linear_update(dx, P, _IV, dx[_IV], dx[_IV + 1], dx[_IV + 2],")],
        FILTER_TESTS),
    "bias-state": (
        "the gyro bias is never estimated: held at zero after every step",
        [(REF, "    x[:] = xm + dx[3:]\n", "    x[:] = xm + dx[3:]\n    x[0:3] = 0.0\n"),
         (KER, "        x[k] = xm[k] + dx[3 + k]\n",
          "        x[k] = xm[k] + dx[3 + k] if k >= 3 else 0.0\n")],
        FILTER_TESTS),
    "scale-state": (
        "the gyro scale error is never estimated: held at zero after every step",
        [(REF, "    x[:] = xm + dx[3:]\n", "    x[:] = xm + dx[3:]\n    x[3:6] = 0.0\n"),
         (KER, "        x[k] = xm[k] + dx[3 + k]\n",
          "        x[k] = xm[k] + dx[3 + k] if (k < 3 or k >= 6) else 0.0\n")],
        FILTER_TESTS),
    "quaternion-mean": (
        "the sigma points' attitudes are averaged as plain quaternions (normalised "
        "arithmetic mean) instead of Kraft's iterative mean",
        [(REF, "    qm = start\n",
          "    return quat.normalize((np.sign(qs @ start)[:, None] * qs).mean(axis=0))\n"),
         (KER, "    for it in range(iterations):\n",
          "    m0 = m1 = m2 = m3 = 0.0\n"
          "    for j in range(m):\n"
          "        sg = 1.0 if qs[j, 0] * m0 + qs[j, 1] * m1 + qs[j, 2] * m2 + qs[j, 3] * m3"
          " >= 0.0 else -1.0\n"
          "        m0 += sg * qs[j, 0]\n"
          "        m1 += sg * qs[j, 1]\n"
          "        m2 += sg * qs[j, 2]\n"
          "        m3 += sg * qs[j, 3]\n"
          "    nn = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2 + m3 * m3)\n"
          "    m0, m1, m2, m3 = m0 / nn, m1 / nn, m2 / nn, m3 / nn\n"
          "    for it in range(0):\n")],
        FILTER_TESTS),
    "covariance": (
        "the attitude's process noise is 100x what the parameters say (an over-cautious "
        "covariance)",
        [(REF, "    att = p.gyro_noise_density ** 2 + (",
          "    att = 100.0 * p.gyro_noise_density ** 2 + ("),
         (KER, "    qa = prm[P_GYRO_ND] ** 2\n", "    qa = 100.0 * prm[P_GYRO_ND] ** 2\n")],
        FILTER_TESTS),
    "kernel-health": (
        "the kernel alone: its health guard takes a non-definite covariance for healthy",
        [(KER, "        return _positive_definite(P, L, n)\n", "        return True\n")],
        FILTER_TESTS),
    "projection-axis": (
        "the camera's optical y axis points up instead of down (a wrong sign)",
        [(PROJ, "                              [0.0, -1.0, 0.0]])",
          "                              [0.0, 1.0, 0.0]])")],
        PROJECTION_TESTS),
    "projection-azimuth": (
        "the equirectangular azimuth runs the wrong way in direction_to_pixel",
        [(PROJ, "    u = (np.pi - lam) * width / (2.0 * np.pi) - 0.5\n",
          "    u = (np.pi + lam) * width / (2.0 * np.pi) - 0.5\n")],
        PROJECTION_TESTS),
}

#: What goes into each temporary copy (benchmarks/: the peer tests import peers.py).
COPY = ("ukf_orientation", "test", "benchmarks", "config", "resource", "docs", "pytest.ini",
        "package.xml", "setup.py", "setup.cfg", "README.md")


class PatternMissing(Exception):
    pass


#: Run before the tests: a mutant that does not even run (a replacement that no longer
#: fits the code around it, e.g. after a function was split) would otherwise count as
#: "caught". Both back-ends of the filter, and one rendered view.
SMOKE = {
    "filter": (
        "import numpy as np\n"
        "from ukf_orientation.core.filter.ukf import estimate, kernel_available\n"
        "t = np.arange(50) * 0.01\n"
        "a = np.tile([0.1, 0.2, 9.8], (50, 1)); g = np.tile([0.01, -0.02, 0.3], (50, 1))\n"
        "for k in ([False, True] if kernel_available() else [False]):\n"
        "    assert np.isfinite(estimate(t, a, g, use_kernel=k)).all()\n"),
    "projection": (
        "import numpy as np\n"
        "from ukf_orientation.core.panorama.projection import PinholeCamera, render_view\n"
        "tex = np.zeros((32, 64, 3), np.uint8)\n"
        "render_view(tex, PinholeCamera.from_fov(16, 12, 60.0), [1.0, 0.0, 0.0, 0.0])\n"),
}


def make_copy(dest: Path) -> None:
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc")
    for name in COPY:
        src = REPO / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=ignore)
        elif src.exists():
            shutil.copy2(src, dest / name)


def apply(dest: Path, edits) -> None:
    for rel, old, new in edits:
        path = dest / rel
        text = path.read_text()
        n = text.count(old)
        if n != 1:
            raise PatternMissing(f"{rel}: pattern found {n} times (want 1): {old.strip()!r}")
        path.write_text(text.replace(old, new))


def _env(dest: Path) -> dict:
    env = dict(os.environ)
    env.update(PYTHONPATH=str(dest), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_STATIC_PEERS="", NUMBA_CACHE_DIR=str(dest / ".numba-cache"),
               UKF_DATA_ROOT=str(dest / "no-real-data"))
    env.setdefault("UKF_TEST_ROS_DOMAIN_ID", "64")
    return env


def smoke(dest: Path, tests: list[str]) -> str | None:
    """None when the copy runs; else the last line of its error."""
    kind = "projection" if tests == PROJECTION_TESTS else "filter"
    proc = subprocess.run([sys.executable, "-c", SMOKE[kind]], cwd=dest, env=_env(dest),
                          capture_output=True, text=True)
    if proc.returncode == 0:
        return None
    return (proc.stderr.strip().splitlines() or ["exit %d" % proc.returncode])[-1]


def run_tests(dest: Path, tests: list[str]) -> tuple[int, list[str], str, float]:
    env = _env(dest)
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-rfE", "-p", "no:cacheprovider",
         "-m", "not slow", *tests], cwd=dest, env=env, capture_output=True, text=True)
    failed = sorted({m.group(1) for m in re.finditer(r"^(?:FAILED|ERROR) (\S+)", proc.stdout,
                                                     re.M)})
    summary = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else proc.stderr[-300:]
    return proc.returncode, failed, summary, time.monotonic() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", choices=sorted(MUTANTS), help="run these mutants")
    ap.add_argument("--keep", action="store_true", help="keep the temporary copies")
    args = ap.parse_args(argv)
    sys.stdout.reconfigure(line_buffering=True)
    names = args.only or list(MUTANTS)
    bad = 0
    with tempfile.TemporaryDirectory(prefix="ukf-mutants-") as tmp:
        tmp = Path(tmp)
        # Baseline: the unmutated copy passes the very tests that are to catch the mutants.
        suites = sorted({t for n in names for t in MUTANTS[n][2]})
        base = tmp / "baseline"
        make_copy(base)
        code, failed, summary, secs = run_tests(base, suites)
        print(f"baseline ({' '.join(suites)}): {summary} [{secs:.0f} s]")
        if code != 0:
            print("  the unmutated copy fails: " + ", ".join(failed))
            return 1
        rows = []
        for name in names:
            what, edits, tests = MUTANTS[name]
            dest = tmp / name
            make_copy(dest)
            try:
                apply(dest, edits)
            except PatternMissing as exc:
                print(f"\n{name}: PATTERN NOT FOUND — {exc}")
                rows.append((name, "pattern not found", 0))
                bad += 1
                continue
            broken = smoke(dest, tests)
            if broken:
                print(f"\n{name}: MUTANT DOES NOT RUN (update the table) — {broken}")
                rows.append((name, "does not run", 0))
                bad += 1
                continue
            code, failed, summary, secs = run_tests(dest, tests)
            status = "caught" if failed else "SURVIVED"
            bad += not failed
            print(f"\n{name}: {what}\n  {status}: {summary} [{secs:.0f} s]")
            for f in failed:
                print(f"    {f}")
            rows.append((name, status, len(failed)))
            if not args.keep:
                shutil.rmtree(dest, ignore_errors=True)
        if args.keep:
            keep = Path(tempfile.mkdtemp(prefix="ukf-mutants-kept-"))
            shutil.copytree(tmp, keep, dirs_exist_ok=True)
            print(f"\ncopies kept in {keep}")
    print("\n| mutant | result | failing tests |\n|---|---|---|")
    for name, status, n in rows:
        print(f"| {name} | {status} | {n} |")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
