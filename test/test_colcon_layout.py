"""Build the package with colcon into a temporary workspace and check it."""

import configparser
import importlib.metadata
import importlib.util
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest
from rmlgs_ros.core.roles import Options

PACKAGE = 'rmlgs_ros'
PACKAGE_ROOT = Path(__file__).resolve().parents[1]
# An executable with an argparse --help that starts no ROS node.
SMOKE_EXECUTABLE = 'demo'

pytestmark = pytest.mark.colcon


def _env(tmp):
    """Environment with this interpreter's bin first and colcon isolated."""
    env = dict(os.environ)
    env['PATH'] = os.path.dirname(sys.executable) + os.pathsep + env.get('PATH', '')
    env['COLCON_HOME'] = str(tmp / 'colcon_home')
    env['COLCON_LOG_PATH'] = str(tmp / 'log')
    env.pop('COLCON_DEFAULTS_FILE', None)
    return env


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    """Build once per session: `colcon build` of the checkout into a tmp dir."""
    if importlib.util.find_spec('colcon_core') is None:
        pytest.skip('colcon is not importable by %s' % sys.executable)
    tmp = tmp_path_factory.mktemp('colcon_ws')
    outputs = ('build', 'install', 'log')
    before = {name for name in outputs if (PACKAGE_ROOT / name).exists()}
    # colcon builds with the interpreter that runs it: run it with this one.
    colcon = [sys.executable, '-c',
              'import sys; from colcon_core.command import main; sys.exit(main())']
    cmd = colcon + [
        '--log-base', str(tmp / 'log'),
        'build',
        '--base-paths', str(PACKAGE_ROOT),
        '--packages-select', PACKAGE,
        '--build-base', str(tmp / 'build'),
        '--install-base', str(tmp / 'install'),
        '--event-handlers', 'console_direct+',
    ]
    proc = subprocess.run(
        cmd, cwd=tmp, env=_env(tmp), stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=600)
    assert proc.returncode == 0, 'colcon build failed:\n' + proc.stdout
    after = {name for name in outputs if (PACKAGE_ROOT / name).exists()}
    assert after <= before, 'colcon left %s in the checkout' % sorted(after - before)
    return tmp


def _installed_console_scripts(install):
    """Console scripts as recorded in the installed egg-info (from setup.py)."""
    found = list((install / PACKAGE / 'lib').glob(
        'python3*/site-packages/%s-*.egg-info/entry_points.txt' % PACKAGE))
    assert len(found) == 1, 'no single installed egg-info: %s' % found
    parser = configparser.ConfigParser()
    parser.read(found[0])
    return dict(parser['console_scripts']) if parser.has_section('console_scripts') else {}


def test_console_scripts_installed(workspace):
    install = workspace / 'install'
    scripts = _installed_console_scripts(install)
    assert SMOKE_EXECUTABLE in scripts
    try:
        dist = importlib.metadata.distribution(PACKAGE)
    except importlib.metadata.PackageNotFoundError:
        dist = None
    if dist is not None:
        # The editable install of scripts/setup read the same setup.py.
        expected = {ep.name: ep.value for ep in dist.entry_points
                    if ep.group == 'console_scripts'}
        assert scripts == expected
    lib = install / PACKAGE / 'lib' / PACKAGE
    for name in scripts:
        path = lib / name
        assert path.is_file(), '%s is not installed' % path
        assert os.access(path, os.X_OK), '%s is not executable' % path


def test_ament_index_and_share(workspace):
    install = workspace / 'install'
    marker = install / PACKAGE / 'share/ament_index/resource_index/packages' / PACKAGE
    assert marker.is_file()
    share = install / PACKAGE / 'share' / PACKAGE
    assert (share / 'package.xml').is_file()
    assert (install / 'setup.bash').is_file()


def test_config_installed(workspace):
    """The parameters file and the Fast DDS profile of a restart (``udp_localhost.xml``)."""
    source = sorted(p.name for p in (PACKAGE_ROOT / 'config').glob('*.*'))
    assert {'rmlgs.yaml', 'udp_localhost.xml'} <= set(source), source
    share = workspace / 'install' / PACKAGE / 'share' / PACKAGE / 'config'
    installed = sorted(p.name for p in share.glob('*.*'))
    assert installed == source
    for name in source:
        assert (share / name).read_bytes() == (PACKAGE_ROOT / 'config' / name).read_bytes()


def _sourced(workspace, command):
    """Run a bash command after sourcing install/setup.bash, outside the checkout."""
    cwd = workspace / 'elsewhere'
    cwd.mkdir(exist_ok=True)
    script = 'source %s && %s' % (workspace / 'install' / 'setup.bash', command)
    bash = shutil.which('bash') or '/bin/bash'
    return subprocess.run(
        [bash, '-c', script], cwd=cwd, env=_env(workspace), stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=120)


def test_module_comes_from_install(workspace):
    proc = _sourced(workspace, "python3 -c 'import rmlgs_ros; print(rmlgs_ros.__file__)'")
    assert proc.returncode == 0, proc.stderr
    module_file = Path(proc.stdout.strip().splitlines()[-1]).resolve()
    install = (workspace / 'install' / PACKAGE).resolve()
    assert install in module_file.parents, \
        '%s imported from %s, not from %s' % (PACKAGE, module_file, install)


def test_executable_starts_from_install(workspace):
    exe = workspace / 'install' / PACKAGE / 'lib' / PACKAGE / SMOKE_EXECUTABLE
    proc = _sourced(workspace, '%s --help' % exe)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'usage' in proc.stdout.lower(), proc.stdout


def test_installed_supervisor_runs_from_install(workspace):
    """
    The installed supervisor, with only install/setup.bash sourced, outside the checkout.

    It finds the installed config file and starts the installed node executables (their
    lib/rmlgs_ros/ paths come from the ament index); the run completes.
    """
    install = (workspace / 'install').resolve()
    report = workspace / 'runs'
    proc = _sourced(workspace, '%s --isolated --steps 30 --no-figures --progress 0 --report-dir %s'
                    % (install / PACKAGE / 'lib' / PACKAGE / 'supervisor', report))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'RMLGS run: env type 1, 30/30 steps' in proc.stdout
    (folder,) = list(report.iterdir())
    config = json.loads((folder / 'config.json').read_text())
    share = install / PACKAGE / 'share' / PACKAGE / 'config' / 'rmlgs.yaml'
    assert config['params_file'] == str(share)
    for name in Options().nodes:
        log = (folder / 'logs' / f'{name}.log').read_text()
        assert 'Traceback' not in log, log
