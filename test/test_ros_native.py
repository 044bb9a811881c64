"""ROS-native behaviour: the user's domain, Ctrl-C on every executable, names taken, orphans."""

import csv
import os
import select
import signal
import subprocess
import time

from helpers import BIN, command_of, diagnosis, finish, leftovers, supervisor
import pytest
import rclpy
from rmlgs_ros.contract import PERFORMANCE, STATUS_QOS
from rmlgs_ros.core.roles import Options
from rmlgs_ros.nodes.graph import NEWCOMER_AGE
from rmlgs_ros.nodes.world_node import WAIT_LOG_PERIOD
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

    def spin_until(self, done, timeout):
        """Spin until ``done()`` or the deadline; return ``done()``."""
        deadline = time.monotonic() + timeout
        while not done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
        return done()

    def nodes(self):
        """Return the full names of the nodes on the graph."""
        return {ns.rstrip('/') + '/' + n for n, ns in self.node.get_node_names_and_namespaces()}

    def close(self):
        """Destroy the probe."""
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def read_until(proc, text, timeout):
    """Read a process's output lines until one holds ``text`` (or ``timeout``); return them."""
    lines, deadline = [], time.monotonic() + timeout
    while time.monotonic() < deadline and \
            select.select([proc.stdout], [], [], max(deadline - time.monotonic(), 0))[0]:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if text in line:
            break
    return lines


def stop_group(proc, timeout=20):
    """SIGINT to the process group (a terminal's Ctrl-C); return (exit code, output)."""
    os.killpg(proc.pid, signal.SIGINT)
    out, _ = proc.communicate(timeout=timeout)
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
        assert f'ROS_DOMAIN_ID={domain_id} ' in hint and 'ros2 topic echo /performance' in hint
        assert probe.spin_until(lambda: len(probe.lines) >= 5, 60), 'no /performance'
        assert probe.lines[-1].startswith('step=')
        expected = {'/world', '/trainer', '/lcs_c', '/lcs_1', '/lcs_2', '/supervisor'}
        assert probe.spin_until(lambda: expected <= probe.nodes(), 30), probe.nodes()
        second = subprocess.run(cmd[:-1] + [str(tmp_path / 'b')], env=env, capture_output=True,
                                text=True, timeout=60)
        assert second.returncode == 2, second.stdout + second.stderr
        errors = second.stderr.strip().splitlines()
        assert len(errors) == 1 and 'already on the graph' in errors[0]
        assert '--isolated' in errors[0] and '--namespace' in errors[0]
        assert 'Traceback' not in second.stdout + second.stderr
    finally:
        probe.close()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out
    assert 'Traceback' not in out


@pytest.mark.parametrize('name', NODES)
def test_ctrl_c_while_busy_is_clean(domain, name):
    """The five nodes by hand; SIGINT to one while the steps run: exit 0, no traceback, FATAL."""
    domain_id, env = domain
    procs = {n: start(n, env) for n in NODES}
    probe = Probe(domain_id)
    outs = {}
    try:
        # Busy: steps going round (the performance line every step).
        busy = probe.spin_until(lambda: len(probe.lines) >= 200, 90)
        code, out = stop_group(procs.pop(name))
    finally:
        probe.close()
        for other, proc in procs.items():
            outs[other] = stop_group(proc)[1]
    assert busy, f'{len(probe.lines)} steps; {name}: {out}; ' + \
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
        time.sleep(NEWCOMER_AGE - WAIT_LOG_PERIOD + 1.0)
        second = start('world', env)
        out, _ = second.communicate(timeout=30)
        assert second.returncode == 2, out
        errors = [line for line in out.splitlines() if 'error' in line.lower()]
        assert len(errors) == 1 and errors[0].startswith('error: ') and '/world' in errors[0]
        assert 'running already' in errors[0] and 'Traceback' not in out, out
        other = start('world', env, namespace='/elsewhere')  # another namespace is fine
        time.sleep(4.0)
        assert other.poll() is None
        assert stop_group(other)[0] == 0
        time.sleep(2.5)
    finally:
        code, out = stop_group(first)
    out = ''.join(seen) + out
    assert code == 0, out
    waiting = [line for line in out.splitlines() if 'waiting for' in line]
    assert len(waiting) >= 2, out  # every few seconds
    assert 'trainer' in waiting[0] and 'lcs_c' in waiting[0] and 'observation' in waiting[0]


def test_no_node_outlives_a_killed_supervisor_and_the_report_is_flushed(tmp_path):
    """SIGKILL of the supervisor: every node ends by itself; steps.csv has whole rows only."""
    proc, tag = supervisor(tmp_path, '--steps', '10000000')
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and 'all 5 nodes discovered' not in proc.stdout.readline():
        pass
    (folder,) = [tmp_path / d for d in os.listdir(tmp_path)]
    while time.monotonic() < deadline and (folder / 'steps.csv').stat().st_size < 20000:
        time.sleep(0.1)
    proc.kill()
    proc.communicate(timeout=10)
    deadline = time.monotonic() + 20
    while leftovers(tag) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = leftovers(tag)
    assert left == [], [command_of(pid) for pid in left]  # which node outlived it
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
    out, _ = proc.communicate(timeout=60)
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
    out, _ = proc.communicate(timeout=180)
    assert proc.returncode == 1, out
    assert 'Traceback' not in out, out
    assert 'No space left on device' in out, out
    assert leftovers(tag) == []
    assert 'RMLGS run: env type 1' in out  # the summary, printed when it cannot be written


def test_a_supervisor_that_lags_loses_no_record(tmp_path):
    """The supervisor stopped for 5 s while the nodes run on: it catches up on every step."""
    proc, tag = supervisor(tmp_path, '--steps', '4000', '--no-figures')
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and 'all 5 nodes discovered' not in proc.stdout.readline():
        pass
    time.sleep(0.5)
    os.kill(proc.pid, signal.SIGSTOP)  # as a starved process: the step loop goes on meanwhile
    time.sleep(5.0)
    os.kill(proc.pid, signal.SIGCONT)
    out = finish(proc, tmp_path, 180)
    assert proc.returncode == 0, out
    (folder,) = [tmp_path / d for d in os.listdir(tmp_path)]
    with open(folder / 'steps.csv', newline='') as f:
        assert [int(r['step']) for r in csv.DictReader(f)] == list(range(4000))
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
