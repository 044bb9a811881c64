"""ROS-native behaviour: the user's domain, Ctrl-C on every executable, names taken, orphans."""

import csv
import os
import shutil
import signal
import subprocess
import sys
import time

from helpers import (BIN, command_of, diagnosis, finish, leftovers, read_until, spin_until,
                     started, supervisor, timeout, wait_for, wait_rows)
import pytest
import rclpy
from rmlgs_ros.contract import PERFORMANCE, STATUS_QOS
from rmlgs_ros.core.roles import Options
from rmlgs_ros.nodes.graph import NEWCOMER_AGE
from rmlgs_ros.nodes.world_node import WAIT_LOG_PERIOD
from rmlgs_ros.supervisor.grants import GRANT_WINDOW
from rmlgs_ros.supervisor.isolation import DomainLock, isolated_env
from std_msgs.msg import String

CONFIG = os.path.join(os.path.dirname(__file__), '..', 'config', 'rmlgs.yaml')
NODES = Options().nodes


@pytest.fixture
def domain():
    """Yield (domain, environment) of a domain this test holds, as a user's ROS_DOMAIN_ID."""
    with DomainLock() as domain_id:
        env = isolated_env(domain_id)
        env.pop('RMLGS_SUPERVISOR_PID', None)
        yield domain_id, env


def start(name, env, *ros_args, namespace='/'):
    """Start a node by hand (a session of its own, as from a terminal); output in a pipe."""
    return subprocess.Popen([os.path.join(BIN, name), '--ros-args', '-r', f'__ns:={namespace}',
                             '--params-file', CONFIG, *ros_args], env=env,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)


class Probe:
    """A node of the test in the run's domain: what another terminal would see."""

    def __init__(self, domain_id, topic='/' + PERFORMANCE):
        self.context = rclpy.Context()
        self.context.init(domain_id=domain_id)
        self.node = rclpy.create_node('probe', context=self.context)
        self.lines = []
        self.node.create_subscription(String, topic, lambda m: self.lines.append(m.data),
                                      STATUS_QOS)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, done, seconds):
        """Spin until ``done()`` or ``seconds`` (scaled) pass; return ``done()``."""
        return spin_until(self.executor, done, seconds)

    def step(self):
        """Return the step of the last performance line (-1 before the first)."""
        return int(self.lines[-1].split(' | ')[0].removeprefix('step=')) if self.lines else -1

    def nodes(self):
        """Return the full names of the nodes on the graph."""
        return {ns.rstrip('/') + '/' + n for n, ns in self.node.get_node_names_and_namespaces()}

    def close(self):
        """Destroy the probe."""
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def stop_group(proc, seconds=20):
    """SIGINT to the process group (a terminal's Ctrl-C); return (exit code, output)."""
    os.killpg(proc.pid, signal.SIGINT)
    out, _ = proc.communicate(timeout=timeout(seconds))
    return proc.returncode, out


def test_the_run_is_in_the_users_domain_and_root_namespace(domain, tmp_path):
    """No --isolated: /performance, /world, ... in ROS_DOMAIN_ID; a second run is refused."""
    domain_id, env = domain
    cmd = [os.path.join(BIN, 'supervisor'), '--steps', '100000', '--progress', '0',
           '--no-figures', '--report-dir', str(tmp_path / 'a')]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    probe = Probe(domain_id)
    try:
        hint = proc.stdout.readline() + proc.stdout.readline()
        assert f'domain {domain_id}, processes' in hint
        watch = 'ros2 topic echo /performance std_msgs/msg/String' if shutil.which('ros2') \
            else 'watch'  # the command that works here
        assert f'ROS_DOMAIN_ID={domain_id} ' in hint and hint.rstrip().endswith(watch)
        assert probe.spin_until(lambda: len(probe.lines) >= 5, 60), 'no /performance'
        assert probe.lines[-1].startswith('step=')
        expected = {'/world', '/trainer', '/lcs_c', '/lcs_1', '/lcs_2', '/supervisor'}
        assert probe.spin_until(lambda: expected <= probe.nodes(), 30), probe.nodes()
        second = subprocess.run(cmd[:-1] + [str(tmp_path / 'b')], env=env, capture_output=True,
                                text=True, timeout=timeout(60))
        assert second.returncode == 2, second.stdout + second.stderr
        errors = second.stderr.strip().splitlines()
        assert len(errors) == 1 and 'already on the graph' in errors[0]
        assert '--isolated' in errors[0] and '--namespace' in errors[0]
        assert 'Traceback' not in second.stdout + second.stderr
    finally:
        probe.close()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=timeout(60))
    assert proc.returncode == 0, out  # a user's stop
    assert 'Traceback' not in out


@pytest.mark.parametrize('name', NODES)
def test_ctrl_c_while_busy_is_clean(domain, name):
    """The five nodes by hand; SIGINT to one while the steps run: exit 0, no traceback, FATAL."""
    domain_id, env = domain
    procs = {n: start(n, env) for n in NODES}
    probe = Probe(domain_id)
    outs = {}
    try:
        # Busy: steps going round (a performance line every performance_period steps).
        busy = probe.spin_until(lambda: probe.step() >= 200, 90)
        code, out = stop_group(procs.pop(name))
    finally:
        probe.close()
        for other, proc in procs.items():
            outs[other] = stop_group(proc)[1]
    assert busy, f'{probe.step()} steps; {name}: {out}; ' + \
        '; '.join(f'{n}: {o}' for n, o in outs.items())
    assert code == 0, out
    assert 'Traceback' not in out and 'FATAL' not in out, out


def test_a_name_taken_is_refused_and_world_says_what_it_waits_for(domain):
    """A second world in the same domain and namespace refuses; the first says what it lacks."""
    _, env = domain
    first = start('world', env)
    try:
        # The first is established: older than NEWCOMER_AGE (its first "waiting for" line comes
        # WAIT_LOG_PERIOD after its node was made; a loaded machine takes seconds to get there).
        seen = read_until(first, 'waiting for', 60)
        assert seen and 'waiting for' in seen[-1], seen
        time.sleep(NEWCOMER_AGE - WAIT_LOG_PERIOD + 1.0)  # an age to reach: the clock's time
        second = start('world', env)
        out, _ = second.communicate(timeout=timeout(30))
        assert second.returncode == 2, out
        errors = [line for line in out.splitlines() if 'error' in line.lower()]
        assert len(errors) == 1 and errors[0].startswith('error: ') and '/world' in errors[0]
        assert 'running already' in errors[0] and 'Traceback' not in out, out
        other = start('world', env, namespace='/elsewhere')  # another namespace is fine
        # Its second "waiting for" line: it is NEWCOMER_AGE old, past refusing its name.
        lines = read_until(other, 'waiting for', 60)
        lines += read_until(other, 'waiting for', 60)
        assert other.poll() is None and sum('waiting for' in t for t in lines) == 2, lines
        assert stop_group(other)[0] == 0
        seen += read_until(first, 'waiting for', 60)  # the first waits on, undisturbed
    finally:
        code, out = stop_group(first)
    out = ''.join(seen) + out
    assert code == 0, out
    waiting = [line for line in out.splitlines() if 'waiting for' in line]
    assert len(waiting) >= 2, out  # every few seconds
    assert 'trainer' in waiting[0] and 'lcs_c' in waiting[0] and 'observation' in waiting[0]


HELD_BY_THE_MIDDLEWARE = """
import sys, time
from rmlgs_ros.nodes import base, factory
base.ORPHAN_GRACE = 1.0
def make():
    node = factory.make_node('world')
    node.destroy_node = lambda: time.sleep(600)  # a shutdown that DDS never lets end
    return node
sys.exit(base.run(make, ['world', *sys.argv[1:]]))
"""


def test_a_stopped_node_that_the_middleware_holds_is_ended(domain):
    """Ctrl-C to a node by hand whose DDS shutdown hangs: the kernel ends it ORPHAN_GRACE later."""
    _, env = domain
    proc = subprocess.Popen([sys.executable, '-c', HELD_BY_THE_MIDDLEWARE, '--ros-args',
                             '--params-file', CONFIG], env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        seen = read_until(proc, 'waiting for', 60)
        assert seen and 'waiting for' in seen[-1], seen
        code, out = stop_group(proc)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert code == -signal.SIGALRM, ''.join(seen) + out


def test_no_node_outlives_a_killed_supervisor_and_the_report_is_flushed(tmp_path):
    """SIGKILL of the supervisor: every node ends by itself; steps.csv has whole rows only."""
    proc, tag = supervisor(tmp_path, '--steps', '10000000')
    started(proc, tmp_path)
    folder = wait_rows(tmp_path, 300, proc, 60)
    proc.kill()
    proc.communicate(timeout=timeout(10))
    # Every node ends by itself (within ORPHAN_GRACE); a failure names the one that outlived it.
    wait_for(lambda: leftovers(tag) == [], 20, 'every node to end',
             lambda: str([command_of(pid) for pid in leftovers(tag)]))
    with open(folder / 'steps.csv', newline='') as f:
        text = f.read()
    assert text.endswith('\n')  # no row cut short: each was flushed whole
    rows = list(csv.reader(text.splitlines()))
    assert [int(r[0]) for r in rows[1:]] == list(range(len(rows) - 1))
    assert len(rows) > 200


def test_a_report_dir_that_cannot_be_written_is_one_line(tmp_path):
    """--report-dir under a file: one line, exit 2, no traceback."""
    (tmp_path / 'file').write_text('')
    proc, tag = supervisor(tmp_path / 'file' / 'runs', '--steps', '10')
    out, _ = proc.communicate(timeout=timeout(60))
    assert proc.returncode == 2, out
    assert out.strip().splitlines() == [out.strip()] and 'report' in out, out
    assert 'Traceback' not in out


@pytest.fixture
def small_disk(tmp_path):
    """Yield a 400 KiB tmpfs (root only), unmounted afterwards."""
    mount = tmp_path / 'disk'
    mount.mkdir()
    done = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=400k', 'tmpfs', str(mount)],
                          capture_output=True)
    if done.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here: {done.stderr.decode().strip()}')
    try:
        yield mount
    finally:
        subprocess.run(['umount', '-l', str(mount)], check=False)


def test_a_full_disk_stops_the_run_cleanly(small_disk):
    """The report's disk fills: every node stops, the reason is said, no traceback."""
    proc, tag = supervisor(small_disk, '--steps', '10000000', '--no-figures')
    out = finish(proc, small_disk, 180)
    assert proc.returncode == 1, out
    assert 'Traceback' not in out, out
    assert 'No space left on device' in out, out
    assert leftovers(tag) == []
    assert 'RMLGS run: env type 1' in out  # the summary, printed when it cannot be written


def test_a_supervisor_that_lags_loses_no_record(tmp_path):
    """The supervisor stopped for 5 s while the nodes run on: it catches up on every step."""
    # Long enough to run on past the window of steps the nodes take ahead meanwhile (the grant).
    steps = 3 * GRANT_WINDOW
    proc, tag = supervisor(tmp_path, '--steps', str(steps), '--no-figures')
    started(proc, tmp_path)
    wait_rows(tmp_path, 50, proc, 60)  # the step loop is going
    os.kill(proc.pid, signal.SIGSTOP)  # as a starved process: the step loop goes on meanwhile
    time.sleep(5.0)  # the length of the stop is the test's input, not a wait
    os.kill(proc.pid, signal.SIGCONT)
    out = finish(proc, tmp_path, 180)
    assert proc.returncode == 0, out
    (folder,) = [tmp_path / d for d in os.listdir(tmp_path)]
    with open(folder / 'steps.csv', newline='') as f:
        assert [int(r['step']) for r in csv.DictReader(f)] == list(range(steps))
    assert leftovers(tag) == []


def run_many(tmp_path, seeds, steps):
    """Start one supervisor per seed at once; assert each has every step once, in order."""
    procs = [(tmp_path / f'seed{seed}', *supervisor(tmp_path / f'seed{seed}', '--steps',
                                                    str(steps), '--no-figures', '--seed',
                                                    str(seed))) for seed in seeds]
    for folder, proc, tag in procs:
        out = finish(proc, folder, 240)
        assert proc.returncode == 0, f'{out}\n{diagnosis(folder, proc)}'
        (report,) = [folder / d for d in os.listdir(folder)]
        with open(report / 'steps.csv', newline='') as f:
            assert [int(r['step']) for r in csv.DictReader(f)] == list(range(steps)), out
        assert leftovers(tag) == []


def test_ten_runs_back_to_back_and_three_at_once_are_all_complete(tmp_path):
    """The monitor never misses the records: 10 short runs one after the other, then 3 at once."""
    for seed in range(10):
        run_many(tmp_path, [seed], 150)
    run_many(tmp_path, [10, 11, 12], 300)
