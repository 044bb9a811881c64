"""
Shared fixtures and helpers of the tests.

A private rclpy context in a ROS domain of its own, spinning, the five nodes on one executor
(``System``), the supervisor as a process, and the pure core's run to compare with. Test modules
import the helpers from here (``from conftest import System``), never from one another. Without
rclpy the tests that need it are not collected (``collect_ignore``), so their modules import it
at the top like any other module.
"""

import csv
import json
import math
import os
import subprocess
import sys
import time
import uuid

import pytest
from rmlgs_ros.core.experiment import Experiment
from rmlgs_ros.core.roles import Options
from rmlgs_ros.core.world import WorldConfig
from rmlgs_ros.report.writer import step_row

try:
    import rclpy
except ImportError:  # no ROS 2 here: only the pure tests run
    rclpy = None
    collect_ignore = ['test_architecture_nodes.py', 'test_checkpoints.py', 'test_config.py',
                      'test_conversions.py',
                      'test_faults.py', 'test_forgery.py', 'test_nodes.py',
                      'test_parameters.py', 'test_record.py', 'test_ros_native.py',
                      'test_supervisor.py', 'test_two_hosts.py']
else:
    from rmlgs_ros import contract as c
    from rmlgs_ros.conversions import performance_from_ros, population_from_ros
    from rmlgs_ros.core.record import check_record
    from rmlgs_ros.nodes.base import make_executor
    from rmlgs_ros.nodes.lcs_node import LcsNode
    from rmlgs_ros.nodes.trainer_node import TrainerNode
    from rmlgs_ros.nodes.world_node import WorldNode

BIN = os.path.dirname(sys.executable)  # the venv's console scripts: the installed executables


@pytest.fixture
def ros_context():
    """Yield an initialised private rclpy Context on a domain no other run is using."""
    from rmlgs_ros.supervisor.isolation import DomainLock, isolated_env
    saved = dict(os.environ)
    with DomainLock() as domain_id:
        os.environ.update({k: v for k, v in isolated_env(domain_id).items()
                           if k.startswith('ROS_')})
        context = rclpy.Context()
        context.init(domain_id=domain_id)
        try:
            yield context
        finally:
            context.try_shutdown()
            os.environ.clear()
            os.environ.update(saved)  # a later test does not inherit this domain


@pytest.fixture
def make_node(ros_context):
    """Yield a function that builds nodes on the test's context; destroy them afterwards."""
    made = []

    def make(cls, *args, **kwargs):
        made.append(cls(*args, context=ros_context, use_global_arguments=False, **kwargs))
        return made[-1]
    yield make
    for node in made:
        node.destroy_node()


def spin_until(executor, done, timeout):
    """Spin ``executor`` until ``done()`` is true or ``timeout`` seconds pass; return it."""
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    return done()


def matches(condition, message):
    """Whether a ternary condition matches a message (written out, independent of the code)."""
    return all(c == '#' or c == m for c, m in zip(condition, message))


def best_rule(cs, message):
    """Return the matching rule with the highest deterministic bid (first on a tie), or None."""
    p = cs.params
    best, best_bid = None, -math.inf
    for rule in cs.rules():
        if matches(rule.condition, message):
            bid = p.c_bid * (p.bid1 + p.bid2 * rule.specificity) * rule.strength
            if bid > best_bid:
                best, best_bid = rule, bid
    return best


def option_args(options):
    """Return the ``-p`` arguments of a run's ``experiment.*`` options (a dict of them)."""
    return [a for k, v in options.items() for a in ('-p', f'experiment.{k}:={v}')]


class System:
    """The five nodes (or, flat, three) and a probe on one executor."""

    def __init__(self, context, env_type, steps, seed, args=(), **options):
        self.options = Options(**options)  # the run's instruments: Experiment's keywords
        args = ['--ros-args', '-p', f'seed:={seed}', '-p', f'steps:={steps}',
                '-p', f'world.env_type:={env_type}', '-p', 'recorders:=1',
                *option_args(options), *args]
        kw = {'context': context, 'cli_args': args, 'use_global_arguments': False}
        self.kw = kw  # to build a node again (a restart)
        self.world = WorldNode(**kw)
        self.trainer = TrainerNode(**kw)
        self.lcs = {name: LcsNode(name, **kw) for name in self.options.lcs_names}
        self.probe = rclpy.create_node('probe', context=context)
        self.records, self.performance, self.lines = [], [], []
        self.populations = {name: [] for name in self.lcs}  # each LCS's samples, as they came
        for name in self.lcs:
            c.subscribe(self.probe, c.lcs_topic(name, 'population'),
                        lambda m, name=name: self.populations[name].append(
                            population_from_ros(m, name)))
        c.subscribe(self.probe, c.STEP_RECORD, self.on_record)
        c.subscribe(self.probe, c.PERFORMANCE_DATA,
                    lambda m: self.performance.append(performance_from_ros(m)))
        c.subscribe(self.probe, c.PERFORMANCE, lambda m: self.lines.append(m.data))
        self.nodes = [self.world, self.trainer, *self.lcs.values(), self.probe]
        self.executor = make_executor(context)
        for node in self.nodes:
            self.executor.add_node(node)

    def on_record(self, msg):
        """Keep the record of the next step (a fuzzer sends forged ones too)."""
        try:
            record = check_record(json.loads(msg.data), options=self.options)
        except ValueError:
            return
        if record['step'] == len(self.records):
            self.records.append(record)

    def run(self, steps, timeout=60.0):
        """Spin until ``steps`` records and the last performance messages (data, line) arrived."""
        def done():
            return len(self.records) >= steps and self.performance \
                and self.performance[-1]['step'] >= steps - 1 \
                and len(self.lines) >= len(self.performance)
        return spin_until(self.executor, done, timeout)

    def close(self):
        """Destroy everything."""
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()


@pytest.fixture
def system_factory(ros_context):
    """Build Systems on the test's context and destroy them afterwards."""
    made = []

    def make(env_type, steps, seed=0, **options):
        made.append(System(ros_context, env_type, steps, seed, **options))
        return made[-1]
    yield make
    for system in made:
        system.close()


def core_run(env_type, steps, seed, **options):
    """Return the same run in the pure core, without ROS: its records and the Experiment."""
    experiment = Experiment(WorldConfig(env_type=env_type), seed=seed, **options)
    records = [experiment.step() for _ in range(steps)]
    for record in records:
        record.pop('outcome', None)
    return records, experiment


def core_records(env_type, steps, seed, **options):
    """Return the records of the same run in the pure core, without ROS."""
    return core_run(env_type, steps, seed, **options)[0]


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


def command_of(pid: int) -> str:
    """Return a process's command line (cut at 200 characters), to name it in a failure."""
    try:
        with open(f'/proc/{pid}/cmdline', 'rb') as f:
            return f.read().replace(b'\0', b' ').decode(errors='replace').strip()[:200]
    except OSError:
        return f'{pid} (ended)'


@pytest.fixture(autouse=True)
def no_process_outlives_its_test():
    """Fail a test that leaves a process behind, and end it, so that no later test meets it."""
    os.environ['RMLGS_TEST_ID'] = test_id = uuid.uuid4().hex  # every child started here has it
    tag = f'RMLGS_TEST_ID={test_id}'
    yield
    deadline = time.monotonic() + 15  # an orphan ends within ORPHAN_GRACE of its supervisor
    while leftovers(tag) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = {pid: command_of(pid) for pid in leftovers(tag)}
    for pid in left:
        try:
            os.kill(pid, 9)
        except ProcessLookupError:
            pass
    assert not left, f'processes outlived the test (killed now): {left}'


def supervisor(tmp_path, *args, **popen):
    """Start the installed supervisor with a tag in its environment; return (process, tag)."""
    tag = f'RMLGS_TEST_TAG={uuid.uuid4().hex}'
    env = {**os.environ, tag.split('=')[0]: tag.split('=')[1]}
    cmd = [os.path.join(BIN, 'supervisor'), '--isolated', '--report-dir', str(tmp_path),
           '--progress', '0', *args]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, **popen)
    return proc, tag


def diagnosis(tmp_path, proc, lines=12) -> str:
    """
    Say what a supervised run in ``tmp_path`` did, to explain a failure.

    The supervisor ``proc`` is killed (its nodes die with it); its last output, the events and
    each node's last log lines are returned.
    """
    proc.kill()
    try:
        out = proc.communicate(timeout=30)[0] or ''
    except (subprocess.TimeoutExpired, ValueError):
        out = ''
    parts = ['supervisor: ' + '\n'.join(out.splitlines()[-lines:])]
    for folder in sorted(tmp_path.iterdir()) if tmp_path.is_dir() else ():
        try:
            with open(folder / 'steps.csv') as f:
                parts.append(f'{folder.name}: {sum(1 for _ in f) - 1} rows in steps.csv')
        except OSError:
            pass
        logs = folder / 'logs'
        names = sorted(os.listdir(logs)) if logs.is_dir() else []
        for name in ['events.csv', *(os.path.join('logs', n) for n in names)]:
            try:
                with open(folder / name, errors='replace') as f:
                    text = f.read().splitlines()[-lines:]
            except OSError:
                continue
            parts.append(f'{name}:\n' + '\n'.join(t[:240] for t in text))
    return '\n'.join(parts)


def finish(proc, tmp_path, timeout) -> str:
    """Wait for a supervisor to end; return its output, or fail saying what its run did."""
    try:
        return proc.communicate(timeout=timeout)[0]
    except subprocess.TimeoutExpired:
        raise AssertionError(f'the supervisor did not end within {timeout} s\n'
                             f'{diagnosis(tmp_path, proc)}') from None


def report_rows(tmp_path):
    """Return the step rows of the only report folder under ``tmp_path``."""
    (folder,) = [tmp_path / d for d in os.listdir(tmp_path)]
    with open(folder / 'steps.csv') as f:
        return folder, list(csv.reader(f))[1:]


def core_rows(env_type, steps, seed, **options):
    """Return the same run's rows from the pure core."""
    experiment = Experiment(WorldConfig(env_type=env_type), seed=seed, **options)
    return [[str(v) for v in step_row(experiment.step())] for _ in range(steps)]
