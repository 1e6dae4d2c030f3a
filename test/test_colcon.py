"""colcon builds this ament_python package and `ros2 run` can find it.

Copies the package sources into a throw-away colcon workspace, runs
``colcon build`` with the colcon of the running venv, then resolves every
console script the way ``ros2 run`` does (ament index -> package prefix ->
``<prefix>/lib/<package>/<executable>``) and runs ``ukf-orientation --help``.
"""

import ast
import glob
import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

PACKAGE = 'ukf_orientation'
REPO_ROOT = Path(__file__).resolve().parents[1]
SOURCES = ['package.xml', 'setup.py', 'setup.cfg',
           'resource', PACKAGE, 'config', 'launch']
BUILD_TIMEOUT_S = 120


def console_script_names(setup_py: Path) -> list[str]:
    """Names in setup.py's module-level CONSOLE_SCRIPTS, read with ast."""
    tree = ast.parse(setup_py.read_text(encoding='utf-8'), str(setup_py))
    for node in tree.body:
        targets = []
        if isinstance(node, ast.Assign):
            targets = node.targets
        elif isinstance(node, ast.AnnAssign) and node.value is not None:
            targets = [node.target]
        if any(isinstance(t, ast.Name) and t.id == 'CONSOLE_SCRIPTS'
               for t in targets):
            entries = ast.literal_eval(node.value)
            names = [entry.split('=', 1)[0].strip() for entry in entries]
            assert all(names), f'malformed CONSOLE_SCRIPTS entry in {entries}'
            return names
    raise AssertionError(f'no module-level CONSOLE_SCRIPTS in {setup_py}')


def test_console_scripts_list_is_parseable():
    names = console_script_names(REPO_ROOT / 'setup.py')
    assert 'ukf-orientation' in names
    assert len(names) == len(set(names)), names


def _copy_sources(dest: Path) -> None:
    ignore = shutil.ignore_patterns('__pycache__', '*.pyc', '*.egg-info')
    dest.mkdir(parents=True)
    for name in SOURCES:
        src = REPO_ROOT / name
        assert src.exists(), f'package source {src} is missing'
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=ignore)
        else:
            shutil.copy2(src, dest / name)


def _clean_env(tmp_path: Path) -> dict:
    env = dict(os.environ)
    # Hermetic colcon: no user defaults/mixins, no ambient workspace.
    env['COLCON_HOME'] = str(tmp_path / 'colcon_home')
    for var in ('COLCON_DEFAULTS_FILE', 'COLCON_PREFIX_PATH',
                'AMENT_PREFIX_PATH', 'PYTHONPATH'):
        env.pop(var, None)
    return env


def _colcon_log(ws: Path) -> str:
    logs = sorted(ws.glob(f'log/latest_build/{PACKAGE}/stdout_stderr.log'))
    return logs[0].read_text(errors='replace') if logs else '(no package log)'


def test_colcon_build_and_ros2_run_resolution(tmp_path, monkeypatch):
    colcon = Path(sys.executable).parent / 'colcon'
    if not colcon.exists():
        pytest.skip(f'colcon not installed next to {sys.executable} '
                    '(install requirements.txt: colcon-common-extensions)')

    ws = tmp_path / 'ws'
    _copy_sources(ws / 'src' / PACKAGE)
    env = _clean_env(tmp_path)

    cmd = [str(colcon), 'build', '--base-paths', 'src',
           '--build-base', 'build', '--install-base', 'install',
           '--event-handlers', 'console_cohesion+',
           'desktop_notification-', 'terminal_title-']
    proc = subprocess.run(cmd, cwd=ws, env=env, capture_output=True,
                          text=True, timeout=BUILD_TIMEOUT_S)
    assert proc.returncode == 0, (
        f'colcon build failed ({proc.returncode})\n'
        f'stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}\n'
        f'package log:\n{_colcon_log(ws)}')

    install = ws / 'install' / PACKAGE
    marker = (install / 'share' / 'ament_index' / 'resource_index' /
              'packages' / PACKAGE)
    assert marker.is_file(), f'ament index marker missing: {marker}'
    assert (install / 'share' / PACKAGE / 'package.xml').is_file()

    # Resolve like `ros2 run`: ament index lookup on AMENT_PREFIX_PATH.
    from ament_index_python.packages import get_package_prefix
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(install))
    prefix = Path(get_package_prefix(PACKAGE))
    assert prefix.resolve() == install.resolve()

    exe_dir = prefix / 'lib' / PACKAGE
    names = console_script_names(REPO_ROOT / 'setup.py')
    for name in names:
        exe = exe_dir / name
        assert exe.is_file(), (
            f'{name} not installed in {exe_dir} (setup.cfg install_scripts?); '
            f'found: {sorted(p.name for p in exe_dir.glob("*"))}')
        assert os.access(exe, os.X_OK), f'{exe} is not executable'

    site = glob.glob(str(install / 'lib' / 'python3*' / 'site-packages'))
    assert len(site) == 1, f'expected one site-packages in {install}: {site}'
    run_env = dict(env)
    run_env['AMENT_PREFIX_PATH'] = str(install)
    run_env['PYTHONPATH'] = site[0]

    # The installed copy (not the repo's editable install) must be imported.
    where = subprocess.run(
        [sys.executable, '-c',
         f'import {PACKAGE}; print({PACKAGE}.__file__)'],
        env=run_env, cwd=tmp_path, capture_output=True, text=True,
        timeout=60)
    assert where.returncode == 0, where.stderr
    assert Path(where.stdout.strip()).resolve().is_relative_to(
        Path(site[0]).resolve()), where.stdout

    # Executed directly, as `ros2 run` does (exercises the shebang).
    helped = subprocess.run([str(exe_dir / 'ukf-orientation'), '--help'],
                            env=run_env, cwd=tmp_path, capture_output=True,
                            text=True, timeout=60)
    assert helped.returncode == 0, (
        f'ukf-orientation --help exited {helped.returncode}\n'
        f'stdout:\n{helped.stdout}\nstderr:\n{helped.stderr}')
    assert 'estimate' in helped.stdout, helped.stdout
