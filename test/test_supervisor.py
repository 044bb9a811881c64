"""The supervisor as a user runs it: nodes as processes, the summary, the report, clean stops."""

import os
import signal
import subprocess

from helpers import (BIN, core_rows, finish, leftovers, report_rows, started, supervisor,
                     timeout, wait_rows)
import pytest
from rmlgs_ros.core.reinforcement import MEASURES
from rmlgs_ros.core.roles import LCS_NAMES


@pytest.mark.parametrize('mode', [(), ('--in-process',)])
def test_run_summary_report_and_no_child_left(tmp_path, mode):
    """A short run: exit 0, a summary, the full report, the same steps as the pure core."""
    proc, tag = supervisor(tmp_path, '--env-type', '3', '--steps', '300', '--seed', '4', *mode)
    out = finish(proc, tmp_path, 120)
    assert proc.returncode == 0, out
    assert 'all 5 nodes discovered' in out
    assert 'RMLGS run: env type 3, 300/300 steps, seed 4' in out
    for name in MEASURES:
        assert f'\n  {name} ' in out
    folder, rows = report_rows(tmp_path)
    assert rows == core_rows(3, 300, 4)  # processes, in-process and the pure core agree
    for name in ('config.json', 'summary.json', 'episodes.csv',
                 *(f'rules/{n}.json' for n in LCS_NAMES)):
        assert (folder / name).is_file(), name
    assert leftovers(tag) == []


def test_ctrl_c_stops_every_node(tmp_path):
    """SIGINT during a long run: every node stops, the rule stores are saved, exit 0."""
    proc, tag = supervisor(tmp_path, '--steps', '10000000')
    lines = started(proc, tmp_path)
    assert len(leftovers(tag)) == 6, ''.join(lines)  # the supervisor and five nodes
    wait_rows(tmp_path, 100, proc, 60)  # it runs a while
    proc.send_signal(signal.SIGINT)
    out = finish(proc, tmp_path, 30)
    assert proc.returncode == 0, out  # a user's stop
    assert leftovers(tag) == []
    folder, rows = report_rows(tmp_path)
    assert len(rows) > 0
    assert (folder / 'rules' / 'lcs_1.json').is_file()


def test_invalid_parameter_is_one_clear_line():
    """An unknown environment type: one line naming the parameter, exit 2, no traceback."""
    proc = subprocess.run([os.path.join(BIN, 'world'), '--ros-args', '-p',
                           'world.env_type:=9'], capture_output=True, text=True,
                          timeout=timeout(30))
    assert proc.returncode == 2
    assert 'env_type' in proc.stderr and 'Traceback' not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_the_monitors_grant_goes_out_again(monkeypatch):
    """A grant lost (or sent before the world listens) must not hold the run: it is repeated."""
    from rmlgs_ros.supervisor import grants as sv
    from rmlgs_ros.contract import GRANT_REPEAT
    from rmlgs_ros.conversions import grant_from_ros
    import types
    sent, now = [], [100.0]
    monkeypatch.setattr(sv.time, 'monotonic', lambda: now[0])
    run = types.SimpleNamespace(monitor=types.SimpleNamespace(steps=0), grant=sv.Grant(
        types.SimpleNamespace(create_publisher=lambda *a: types.SimpleNamespace(
            publish=sent.append))))

    def grant():
        run.grant.update(run.monitor.steps)

    grant()
    now[0] += GRANT_REPEAT / 2
    grant()  # too soon, nothing new: nothing sent
    now[0] += GRANT_REPEAT
    grant()  # the same grant again
    run.monitor.steps = sv.GRANT_EVERY
    grant()  # new records: a larger grant at once
    assert [grant_from_ros(m) for m in sent] == [
        (0, sv.GRANT_WINDOW), (0, sv.GRANT_WINDOW), (0, sv.GRANT_EVERY + sv.GRANT_WINDOW)]
