"""The supervisor as a user runs it: nodes as processes, the summary, the report, clean stops."""

import json
import os
import signal
import subprocess

from helpers import (BIN, core_rows, finish, leftovers, report_rows, started, supervisor,
                     timeout, wait_rows)
import pytest
from rmlgs_ros.core.classifier import PRESETS
from rmlgs_ros.core.experiment import Experiment
from rmlgs_ros.core.reinforcement import MEASURES
from rmlgs_ros.core.roles import LCS_NAMES
from rmlgs_ros.core.world import WorldConfig
from rmlgs_ros.report.writer import step_row
import yaml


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


def test_the_paper_preset_runs_in_the_nodes(tmp_path):
    """--preset paper: the nodes run the paper's engine, step for step the core's; it is named."""
    proc, tag = supervisor(tmp_path, '--steps', '300', '--seed', '2', '--preset', 'paper',
                           '--in-process', '--no-figures')
    out = finish(proc, tmp_path, 120)
    assert proc.returncode == 0, out
    assert 'RMLGS run: env type 1, 300/300 steps, seed 2, preset paper' in out
    folder, rows = report_rows(tmp_path)
    experiment = Experiment(WorldConfig(env_type=1), seed=2, preset='paper')
    assert rows == [[str(v) for v in step_row(experiment.step())] for _ in range(300)]
    for name in ('config.json', 'summary.json'):
        assert json.loads((folder / name).read_text())['preset'] == 'paper'
    ran = yaml.safe_load((folder / 'parameters.yaml').read_text())['/**']['ros__parameters']
    assert {k: ran[f'lcs.{k}'] for k in PRESETS['paper']} == PRESETS['paper']
    assert leftovers(tag) == []


def test_the_preset_wins_over_the_files_and_set_over_it(tmp_path):
    """A file's lcs.* value gives way to the preset's, a --set value wins over both."""
    from rmlgs_ros.supervisor.cli import make_parser, parse_args
    path = tmp_path / 'mine.yaml'
    path.write_text(yaml.safe_dump({'/**/lcs_1': {'ros__parameters': {
        'lcs.covering': True, 'lcs.c_bid': 0.3}}}))
    args = parse_args(['--params-file', str(path), '--preset', 'paper',
                       '--set', 'lcs_2:lcs.action_set=true'])
    params = args.user_params
    assert params['/**/lcs_1']['ros__parameters'] == {'lcs.covering': False, 'lcs.c_bid': 0.3}
    assert params['/**/lcs_2']['ros__parameters'] == {'lcs.action_set': True}
    assert params['/**']['ros__parameters'] == {f'lcs.{k}': v for k, v in PRESETS['paper'].items()}
    assert parse_args([]).user_params['/**']['ros__parameters'] == {}  # default: no values
    assert ', '.join(PRESETS) in ' '.join(make_parser().format_help().split())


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
