"""The supervisor as a user runs it: nodes as processes, the summary, the report, clean stops."""

import csv
import os
import signal
import subprocess
import sys
import time
import uuid

import pytest

pytest.importorskip('rclpy')

from rmlgs_ros.core.hierarchy import Experiment  # noqa: E402
from rmlgs_ros.core.world import WorldConfig  # noqa: E402
from rmlgs_ros.report.writer import step_row  # noqa: E402

BIN = os.path.dirname(sys.executable)


def leftovers(tag):
    """Return the pids of processes whose environment carries ``tag``."""
    pids = []
    for pid in filter(str.isdigit, os.listdir('/proc')):
        try:
            with open(f'/proc/{pid}/environ', 'rb') as f:
                if tag.encode() in f.read():
                    pids.append(int(pid))
        except OSError:
            continue
    return pids


def supervisor(tmp_path, *args, **popen):
    """Start the installed supervisor with a tag in its environment; return (process, tag)."""
    tag = f'RMLGS_TEST_TAG={uuid.uuid4().hex}'
    env = {**os.environ, tag.split('=')[0]: tag.split('=')[1]}
    cmd = [os.path.join(BIN, 'supervisor'), '--isolated', '--report-dir', str(tmp_path),
           '--progress', '0', *args]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, **popen)
    return proc, tag


def report_rows(tmp_path):
    """Return the step rows of the only report folder under ``tmp_path``."""
    (folder,) = [tmp_path / d for d in os.listdir(tmp_path)]
    with open(folder / 'steps.csv') as f:
        return folder, list(csv.reader(f))[1:]


def core_rows(env_type, steps, seed):
    """Return the same run's rows from the pure core."""
    experiment = Experiment(WorldConfig(env_type=env_type), seed=seed)
    return [[str(v) for v in step_row(experiment.step())] for _ in range(steps)]


@pytest.mark.parametrize('mode', [(), ('--in-process',)])
def test_run_summary_report_and_no_child_left(tmp_path, mode):
    """A short run: exit 0, a summary, the full report, the same steps as the pure core."""
    proc, tag = supervisor(tmp_path, '--env-type', '3', '--steps', '300', '--seed', '4', *mode)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, out
    assert 'all 5 nodes discovered' in out
    assert 'RMLGS run: env type 3, 300/300 steps, seed 4' in out
    for name in ('lcs_c', 'lcs_1', 'lcs_2', 'system'):
        assert f'\n  {name} ' in out
    folder, rows = report_rows(tmp_path)
    assert rows == core_rows(3, 300, 4)  # processes, in-process and the pure core agree
    for name in ('config.json', 'summary.json', 'episodes.csv', 'rules/lcs_c.json',
                 'rules/lcs_1.json', 'rules/lcs_2.json'):
        assert (folder / name).is_file(), name
    assert leftovers(tag) == []


def test_ctrl_c_stops_every_node(tmp_path):
    """SIGINT during a long run: every node stops, the rule stores are saved, exit 130."""
    proc, tag = supervisor(tmp_path, '--steps', '10000000')
    lines = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        lines.append(proc.stdout.readline())
        if 'all 5 nodes discovered' in lines[-1]:
            break
    assert len(leftovers(tag)) == 6, ''.join(lines)  # the supervisor and five nodes
    while time.monotonic() < deadline and len(report_rows(tmp_path)[1]) < 100:
        time.sleep(0.2)  # let it run a while
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 130, out
    assert leftovers(tag) == []
    folder, rows = report_rows(tmp_path)
    assert len(rows) > 0
    assert (folder / 'rules' / 'lcs_1.json').is_file()


def test_invalid_parameter_is_one_clear_line():
    """An unknown environment type: one line naming the parameter, exit 2, no traceback."""
    proc = subprocess.run([os.path.join(BIN, 'world'), '--ros-args', '-p',
                           'world.env_type:=9'], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    assert 'env_type' in proc.stderr and 'Traceback' not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
