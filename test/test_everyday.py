"""The supervisor in everyday use: bad starts, --ros-args, the user's values, watching, Ctrl-C."""

import json
import os
import re
import shutil
import signal
import subprocess
import time

from helpers import (BIN, deadline, diagnosis, finish, leftovers, ROOT, supervisor, timeout,
                     wait_for)
import yaml

SUPERVISOR = os.path.join(BIN, 'supervisor')


def refused(tmp_path, *args):
    """Run a supervisor that must refuse to start; return its one line of error."""
    proc = subprocess.run([SUPERVISOR, '--report-dir', str(tmp_path / 'runs'), *args],
                          capture_output=True, text=True, timeout=timeout(60))
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert proc.stdout == '' and 'Traceback' not in proc.stderr, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('error: '), proc.stderr
    runs = tmp_path / 'runs'
    assert not runs.exists() or not os.listdir(runs)  # no report folder, no summary
    return lines[0]


def config_copy(tmp_path, **sections) -> str:
    """Write config/rmlgs.yaml with ``sections`` ({section: {name: value}}) merged; its path."""
    with open(ROOT / 'config' / 'rmlgs.yaml') as f:
        params = yaml.safe_load(f)
    for key, values in sections.items():
        params.setdefault(key, {}).setdefault('ros__parameters', {}).update(values)
    path = tmp_path / 'mine.yaml'
    path.write_text(yaml.safe_dump(params))
    return str(path)


def started(proc, text, seconds=60) -> list:
    """Read the supervisor's lines until one holds ``text``; return them."""
    lines, end = [], deadline(seconds)
    while time.monotonic() < end:
        lines.append(proc.stdout.readline())
        if text in lines[-1] or not lines[-1]:
            break
    assert text in lines[-1], ''.join(lines)
    return lines


def only_folder(path):
    """Return the one report folder under ``path``."""
    (folder,) = [path / d for d in os.listdir(path)]
    return folder


def test_a_missing_or_malformed_parameter_file_is_one_line(tmp_path):
    """A missing file, a malformed one: one line, exit 2, no summary, no report folder."""
    assert 'missing.yaml' in refused(tmp_path, '--params-file', str(tmp_path / 'missing.yaml'))
    (tmp_path / 'bad.yaml').write_text('/**: [\n')
    assert 'bad.yaml' in refused(tmp_path, '--params-file', str(tmp_path / 'bad.yaml'))
    (tmp_path / 'list.yaml').write_text('- 1\n')
    assert 'not a ROS 2 parameter file' in refused(tmp_path, '--params-file',
                                                   str(tmp_path / 'list.yaml'))


def test_a_bad_argument_is_one_line_and_leaves_nothing(tmp_path):
    """An unknown option, a ROS argument that cannot apply to a run: one line, exit 2."""
    assert '--bogus' in refused(tmp_path, '--bogus')
    assert '--log-level' in refused(tmp_path, '--isolated', '--steps', '20', '--ros-args',
                                    '--log-level', 'debug')
    assert '__node:=x' in refused(tmp_path, '--isolated', '--steps', '20', '--ros-args',
                                  '-r', '__node:=x')
    assert '/a' in refused(tmp_path, '--namespace', '/a', '--ros-args', '-r', '__ns:=/b')


def test_a_name_of_no_parameter_is_refused_naming_the_closest(tmp_path):
    """--set, -p and a file entry that name no parameter of their node: the closest names."""
    line = refused(tmp_path, '--set', 'world.envtype=3')
    assert 'world.envtype' in line and 'world.env_type' in line
    line = refused(tmp_path, '--set', 'lcs_1:lcs.cbid=0.2')
    assert 'lcs_1' in line and 'lcs.c_bid' in line
    assert 'lcs.c_bid' in refused(tmp_path, '--ros-args', '-p', 'lcs.c_bidd:=0.2')
    path = config_copy(tmp_path, **{'/**/trainer': {'trainer.rewrd': 10.0}})
    assert 'trainer.reward' in refused(tmp_path, '--params-file', path)
    assert 'lcs_1' in refused(tmp_path, '--set', 'lcs_9:lcs.c_bid=0.2')
    assert '[1, 2, 3, 4]' in refused(tmp_path, '--set', 'world.env_type=7')
    assert 'not an integer' in refused(tmp_path, '--set', "steps='5'")


def test_the_users_file_values_win_unless_a_flag_is_given(tmp_path):
    """world.env_type, steps, seed and the instruments of the file; a flag given wins."""
    from rmlgs_ros.supervisor.cli import parse_args
    path = config_copy(tmp_path, **{'/**/world': {'world.env_type': 3, 'steps': 77},
                                    '/**': {'seed': 5, 'experiment.schedule': 'modular',
                                            'experiment.population_period': 20}})
    args = parse_args(['--params-file', path])
    assert (args.env_type, args.steps, args.seed) == (3, 77, 5)
    assert (args.options.schedule, args.options.population_period) == ('modular', 20)
    args = parse_args(['--params-file', path, '--env-type', '2', '--seed', '1'])
    assert (args.env_type, args.steps, args.seed) == (2, 77, 1)
    args = parse_args(['--set', 'world.env_type=4', '--ros-args', '-p', 'steps:=9'])
    assert (args.env_type, args.steps) == (4, 9)
    args = parse_args(['--params-file', str(ROOT / 'config' / 'rmlgs.yaml')])
    assert (args.env_type, args.steps, args.seed) == (1, 2000, 0)  # the world's steps 0: unset


def test_ros_args_are_the_whole_runs(tmp_path):
    """-r __ns:= is the run's namespace, -p and --set reach the nodes; parameters.yaml as ran."""
    path = config_copy(tmp_path, **{'/**/world': {'world.env_type': 3}})
    proc, tag = supervisor(tmp_path / 'runs', '--steps', '200', '--no-figures', '--params-file',
                           path, '--set', 'lcs_1:lcs.c_bid=0.2', '--ros-args', '-r',
                           '__ns:=/robot1', '-p', 'trainer.reward:=20.0',
                           start_new_session=True)
    out = finish(proc, tmp_path / 'runs', 120)
    assert proc.returncode == 0, out
    assert 'namespace /robot1' in out and 'env type 3, 200/200 steps' in out
    folder = only_folder(tmp_path / 'runs')
    summary = json.loads((folder / 'summary.json').read_text())
    assert summary['namespace'] == '/robot1' and summary['env_type'] == 3
    ran = yaml.safe_load((folder / 'parameters.yaml').read_text())
    assert ran['/**/world']['ros__parameters']['world.env_type'] == 3
    assert ran['/**/lcs_1']['ros__parameters']['lcs.c_bid'] == 0.2
    assert ran['/**']['ros__parameters']['trainer.reward'] == 20.0
    assert leftovers(tag) == []


def test_watch_and_the_progress_bar(tmp_path):
    """The hint names what works here; watch follows the run to its end; the bar: k/N, rate."""
    proc, tag = supervisor(tmp_path, '--steps', '600', '--no-figures', '--progress', '0.2',
                           start_new_session=True)
    hint = started(proc, 'watch it from another terminal')[-1].split(': ', 1)[1].split()
    if shutil.which('ros2'):
        assert hint[-4:-1] == ['ros2', 'topic', 'echo'] and hint[-1] == 'std_msgs/msg/String'
        assert hint[-2].endswith('/performance')
        command = [os.path.join(BIN, 'watch'), '--namespace', hint[-2].rsplit('/', 1)[0]]
    else:
        command = [w for w in hint if '=' not in w]
        assert os.path.basename(command[0]) == 'watch' and command[1] == '--namespace'
        command[0] = os.path.join(BIN, 'watch')
    env = {**os.environ, **dict(w.split('=', 1) for w in hint if '=' in w)}
    watch = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             text=True, start_new_session=True)
    out = finish(proc, tmp_path, 120)
    assert proc.returncode == 0, out
    try:
        seen = watch.communicate(timeout=timeout(30))[0]
    except subprocess.TimeoutExpired:
        os.killpg(watch.pid, signal.SIGINT)
        raise AssertionError(f'watch did not end: {watch.communicate()[0]}') from None
    assert watch.returncode == 0 and 'step 600/600' in seen, seen
    assert re.search(r'step 600/600 \|.*\| [\d.]+step/s', out), out
    assert re.search(r'step \d+/600 .*, \S+ left', out), out
    assert 'step=' not in out  # not the trainer's performance line
    assert leftovers(tag) == []


def test_ctrl_c_is_a_normal_stop(tmp_path):
    """
    One SIGINT to the group: all gone, exit 0, a whole report, interrupted at k.

    How long it takes (3 s at most on an idle machine) is the speed benchmark's figure: a busy
    machine makes it longer.
    """
    proc, tag = supervisor(tmp_path, '--steps', '100000', start_new_session=True)
    started(proc, 'all 5 nodes discovered')
    folder = only_folder(tmp_path)
    wait_for(lambda: len((folder / 'steps.csv').read_text().splitlines()) > 200, 60,
             '200 steps', lambda: diagnosis(tmp_path, proc))
    os.killpg(proc.pid, signal.SIGINT)
    try:
        out = proc.communicate(timeout=timeout(30))[0]
    except subprocess.TimeoutExpired:
        raise AssertionError(f'not stopped within 30 s\n{diagnosis(tmp_path, proc)}') from None
    wait_for(lambda: not leftovers(tag), 10, "the run's processes to end")
    assert proc.returncode == 0, out
    summary = json.loads((folder / 'summary.json').read_text())
    k = summary['steps_done']
    assert summary['interrupted'] is True and summary['failure'] is None and k >= 200
    assert len((folder / 'steps.csv').read_text().splitlines()) == k + 1
    assert f'interrupted at step {k} of 100000' in out
    assert f'figures {folder}' in out and 'error' not in out, out
    assert (folder / 'rules' / 'lcs_1.json').is_file()


def test_a_refused_run_leaves_nothing(tmp_path):
    """A second supervisor where a run is: its one line, no summary, no report folder."""
    proc, tag = supervisor(tmp_path / 'a', '--namespace', '/same', '--steps', '100000',
                           '--no-figures', start_new_session=True)
    try:
        domain = re.search(r'domain (\d+),', started(proc, 'domain ')[-1]).group(1)
        started(proc, 'all 5 nodes discovered')
        line = refused(tmp_path, '--domain-id', domain, '--discovery', 'localhost',
                       '--namespace', '/same', '--steps', '100')
        assert 'already on the graph' in line
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        out = proc.communicate(timeout=timeout(30))[0]
    assert proc.returncode == 0, out


def test_help_names_set_and_ros_args():
    """--help says how --set and --ros-args apply to the run."""
    proc = subprocess.run([SUPERVISOR, '--help'], capture_output=True, text=True,
                          timeout=timeout(30))
    assert proc.returncode == 0 and '[NODE:]NAME=VALUE' in proc.stdout
    assert '__ns:=' in proc.stdout
