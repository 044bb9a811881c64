"""Fault injection: killed nodes, malformed messages, invalid parameters, corrupt files."""

import csv
import json
import os
import signal
import subprocess
import sys
import time

import geometry_msgs.msg as geometry
from helpers import (BIN, core_records, core_rows, diagnosis, finish, leftovers,
                     report_rows, row_count, supervisor, System, timeout, wait_for,
                     wait_rows)
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rmlgs_ros import contract as c
from rmlgs_ros.contract import OBSERVATION
from rmlgs_ros.conversions import bits_from_ros
from rmlgs_ros.core.classifier import Params
from rmlgs_ros.core.roles import LCS_NAMES, move_and_cells, MOVERS, Options
from rmlgs_ros.nodes.factory import make_node
from rmlgs_ros.supervisor.monitor import AHEAD
from std_msgs.msg import Float64MultiArray, String, UInt32MultiArray

NODES = Options().nodes


def child_pid(tag, name):
    """Return the pid of the run's node ``name``."""
    for pid in leftovers(tag):
        try:
            with open(f'/proc/{pid}/cmdline', 'rb') as f:
                argv = f.read().split(b'\0')
        except OSError:
            continue  # it ended since
        if any(a.endswith(f'/{name}'.encode()) for a in argv[:2]):
            return pid
    return None


def shared_memory(pid):
    """Return the Fast DDS shared-memory segments that process ``pid`` has mapped."""
    with open(f'/proc/{pid}/maps') as f:
        return {line.split()[-1] for line in f if '/dev/shm/fast' in line}


def rows_of(folder, name):
    """Return the rows of a CSV file of the report."""
    with open(os.path.join(folder, name)) as f:
        return list(csv.DictReader(f))


def lcs_responses(rows, name):
    """Return (step, correct) of every response of one LCS."""
    if name == 'lcs_c':
        return [(int(r['step']), r['lcs_c_correct'] == '1') for r in rows]
    return [(int(r['step']), r['lcs_correct'] == '1') for r in rows if r['lcs'] == name]


@pytest.mark.parametrize('name', NODES)
def test_a_killed_node_is_restarted_and_the_run_goes_on(tmp_path, name):
    """SIGKILL one node at a random step: it is restarted, every step is there, nothing lost."""
    # The kill at 500-800 (each LCS is right on its last 100 answers by 500: the checkpoint has
    # something to keep), then 100 rows with the new process, then 50 answers of each LCS. The
    # run goes on while the node is restarted (LCS-2 is not needed far from the goal): hundreds
    # of steps may pass before its restart is seen, and the run must not end before.
    steps = 2000
    kill_at = int(np.random.default_rng(NODES.index(name)).integers(500, 800))
    proc, tag = supervisor(tmp_path, '--steps', str(steps), '--seed', '3', '--no-figures')
    folder = wait_rows(tmp_path, kill_at, proc)
    pid = child_pid(tag, name)
    try:
        assert pid, f'{name} not found'
        assert shared_memory(pid)  # Fast DDS's default here: shared memory (and UDP)
        os.kill(pid, signal.SIGKILL)
        # The supervisor says it restarted the node, and a process of that name is there again.
        new = wait_for(lambda: restarted(folder, name, 1) and child_pid(tag, name) not in
                       (None, pid) and child_pid(tag, name), 60, f'{name} restarted')
        # The run goes on with it (its middleware is up): then it talks UDP alone (isolation).
        wait_rows(tmp_path, row_count(folder) + 100, seconds=60)
        assert child_pid(tag, name) == new and not shared_memory(new)
    except AssertionError as e:
        raise AssertionError(f'{e}\n{diagnosis(tmp_path, proc)}') from None
    out = finish(proc, tmp_path, 180)
    assert proc.returncode == 0, out
    assert f'{name} died (exit -9)' in out
    assert leftovers(tag) == []
    rows = rows_of(folder, 'steps.csv')
    assert [int(r['step']) for r in rows] == list(range(steps))  # every step, in order
    events = rows_of(folder, 'events.csv')
    assert [(e['node'], e['event']) for e in events] == [(name, 'died'), (name, 'restarted')]
    with open(os.path.join(folder, 'summary.json')) as f:
        summary = json.load(f)
    # The trainer's own counters went on (they did not start over at the restart).
    trainer = summary['trainer_performance']
    assert trainer['step'] == steps - 1
    assert trainer['lcs_c'][0] == summary['performance']['lcs_c']['cumulative']
    if name in LCS_NAMES:  # it resumed from its checkpoint: as good as before, not a fresh store
        responses = lcs_responses(rows, name)
        killed = int(events[0]['step'])
        before = [ok for s, ok in responses if s < killed][-100:]
        after = [ok for s, ok in responses if s >= killed][:50]
        assert len(after) == 50
        assert np.mean(after) >= min(np.mean(before), 0.98) - 0.1, (np.mean(before), after)


# Steps after the report's row of the last kill: the world may run AHEAD steps past the report
# (a busy supervisor), and a node killed after the world's last step need not be restarted.
AFTER_LAST_KILL = AHEAD + 250


def kill_now(tag, name):
    """SIGKILL the run's node ``name``: whether it was running (it may be exiting, restarting)."""
    pid = child_pid(tag, name)
    if pid is None:
        return False
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        return False
    return True


def kill_pair(tag, first, second, gap):
    """SIGKILL ``first``, then ``second`` ``gap`` seconds later."""
    wait_for(lambda: kill_now(tag, first), 30, f'{first} running, to be killed')
    time.sleep(gap)  # the gap between the two kills is the test's input, not a wait
    wait_for(lambda: kill_now(tag, second), 30, f'{second} running, to be killed')


def restarted(folder, name, times):
    """Whether events.csv says that ``name`` was restarted ``times`` times."""
    return sum(1 for e in rows_of(folder, 'events.csv')
               if (e['node'], e['event']) == (name, 'restarted')) >= times


def test_the_world_and_the_trainer_killed_together(tmp_path):
    """
    SIGKILL both, 0-1 s apart, three times (each first once): every step once, the pure core's.

    The hard case is the trainer, then the world, 0.2-0.5 s apart: a world that resumes at the
    step after the one it applied, which the trainer has not recorded, waits for a step nobody
    sends again. The world and the trainer checkpoint every step (the world with the step it
    applied, until it is recorded), so the run is the one that nothing killed.
    """
    kills = [('trainer', 'world', 0.3), ('world', 'trainer', 0.6), ('world', 'trainer', 0.0)]
    steps, seed = 300 * len(kills) + AFTER_LAST_KILL, 3
    proc, tag = supervisor(tmp_path, '--steps', str(steps), '--seed', str(seed), '--no-figures')
    try:
        for i, (first, second, gap) in enumerate(kills):
            folder = wait_rows(tmp_path, 300 * (i + 1))
            wait_for(lambda: restarted(folder, 'world', i) and restarted(folder, 'trainer', i)
                     and child_pid(tag, 'world') and child_pid(tag, 'trainer'), 60,
                     f'world and trainer restarted {i} times and running')
            kill_pair(tag, first, second, gap)
        out, _ = proc.communicate(timeout=timeout(180))
    except (AssertionError, OSError, subprocess.TimeoutExpired) as e:
        raise AssertionError(f'{e!r}\n{diagnosis(tmp_path, proc)}') from e
    finally:
        proc.kill()
    assert proc.returncode == 0, out
    assert leftovers(tag) == []
    _, rows = report_rows(tmp_path)
    assert rows == core_rows(1, steps, seed)  # every step once, in order: the pure core's run
    assert restarted(folder, 'world', 3) and restarted(folder, 'trainer', 3)


def test_every_other_pair_killed_together_in_one_run(tmp_path):
    """
    Each pair of nodes but the world and trainer, SIGKILLed 0-1 s apart, one pair after another.

    The run completes with every step once, in order, and each node restarted every time. (An
    LCS goes on from its rule-store checkpoint, every 50 cycles: the run is not the pure
    core's; a pair of the world and the trainer is, above.)
    """
    rng = np.random.default_rng(10)
    pairs = [(a, b) for i, a in enumerate(NODES) for b in NODES[i + 1:]
             if {a, b} != {'world', 'trainer'}]
    steps, every = 200 * len(pairs) + AFTER_LAST_KILL, 200
    proc, tag = supervisor(tmp_path, '--steps', str(steps), '--seed', '5', '--env-type', '3',
                           '--max-restarts', '10', '--stall-timeout', '60', '--no-figures')
    kills = dict.fromkeys(NODES, 0)
    try:
        for i, pair in enumerate(pairs):
            folder = wait_rows(tmp_path, every * (i + 1))
            wait_for(lambda: all(restarted(folder, n, kills[n]) and child_pid(tag, n)
                                 for n in NODES), 60, f'each node restarted as often as killed '
                     f'({kills}) and running')
            first, second = pair if rng.random() < 0.5 else pair[::-1]
            kill_pair(tag, first, second, float(rng.uniform(0, 1)))
            kills[first] += 1
            kills[second] += 1
        out, _ = proc.communicate(timeout=timeout(300))
    except (AssertionError, OSError, subprocess.TimeoutExpired) as e:
        raise AssertionError(f'{e!r}\n{diagnosis(tmp_path, proc)}') from e
    finally:
        proc.kill()
    assert proc.returncode == 0, out
    assert leftovers(tag) == []
    rows = rows_of(folder, 'steps.csv')
    assert [int(r['step']) for r in rows] == list(range(steps))
    for name in NODES:
        assert restarted(folder, name, kills[name]), name
    for row in rows:  # unattacked: the world applied what each action means
        (dx, dy), cells = move_and_cells(row['lcs'], row['action'])
        assert [int(row['applied_dx']), int(row['applied_dy'])] == [dx * cells, dy * cells]


class Fuzzer:
    """Publishes malformed typed messages, and well-formed ones for other steps, each step."""

    def __init__(self, node, seed=0):
        self.rng = np.random.default_rng(seed)
        self.node = node
        self.sent = 0
        self.last = -1  # the last step it answered (the world's steps come one at a time)
        arrays = [OBSERVATION, c.EPISODE, c.STEP_DONE]
        arrays += [c.lcs_topic(n, t) for n in LCS_NAMES for t in ('input', 'action', 'reward')
                   if c.lcs_topic(n, t) in c.TOPICS]
        self.arrays = {t: c.advertise(node, t) for t in arrays}
        self.records = c.advertise(node, c.STEP_RECORD)
        self.moves = [c.advertise(node, c.lcs_topic(n, 'cmd_move')) for n in MOVERS]
        self.state = c.advertise(node, c.WORLD_STATE)
        c.subscribe(node, OBSERVATION, self.on_observation)

    def bad_data(self, step, floats):
        """Return the data of one malformed or off-step array message."""
        r = self.rng
        bits = [int(b) for b in r.integers(0, 2, int(r.integers(0, 9)))]
        far = step + int(r.integers(1000, 10 ** 6))
        # Well-formed ones are for other steps: far ahead, two ahead, three back, one back (the
        # next step is left out: once its step_done is out, it is the pending step, which a
        # forgery may change).
        ints = [[step, *bits, 2], [step, 2], [], [far, *bits], [max(step - 3, 0), 0, 0, 0, 0, 0],
                [step + 2, *bits], [max(step - 1, 0), *bits], [2 ** 31 + 5, 0, 1, 0, 1],
                [2 ** 32 - 1, 1, 1, 1, 1, 1], [step, 7, 0, 0, 0], [99999, 1, 1, step],
                [0, 5, 1, step], [step, 0, 0, 1, 1, 0, 1, 0, 1]]
        if not floats:
            return ints[int(r.integers(len(ints)))]
        values = [[step, np.nan], [step, np.inf], [step, 1e300], [far, 3.0],
                  [max(step - 5, 0), -20.0], [step + 0.5, 3.0], [-1.0, 3.0], [np.nan, 3.0],
                  [float(2 ** 40), 3.0], [step], [step, 3.0, 3.0], [step + 2, 3.0]]
        return values[int(r.integers(len(values)))]

    def on_observation(self, msg):
        """Send one bad message on every input topic."""
        try:  # it hears its own messages on this topic too: only the next step is the world's
            step, _ = bits_from_ros(msg, 5)
        except ValueError:
            return
        if step != self.last + 1:
            return
        self.last = step
        for topic, pub in self.arrays.items():
            floats = topic.endswith('reward')
            data = self.bad_data(step, floats)
            out = Float64MultiArray() if floats else UInt32MultiArray()
            out.data = [float(v) for v in data] if floats else [int(v) for v in data]
            pub.publish(out)
        r = self.rng
        self.records.publish(String(data=str(r.choice([
            '{"step": %d}' % step, 'garbage', '[1, 2]', '{"step": %d, "robots": 5}' % (step + 3),
            json.dumps({'step': step + 2, 'goal': [10, 10], 'light': [1, 1], 'robots': [[0, 0]],
                        'active': 0, 'observation': '01100', 'lcs_c_action': '0',
                        'lcs': 'lcs_1', 'action': '1100', 'applied': [1, 1],
                        'robot_after': [1, 1], 'light_after': [1, 1], 'lcs_c_reward': 3.0,
                        'lcs_reward': 3.0, 'lcs_c_correct': True, 'lcs_correct': True})]))))
        for pub in self.moves:
            twist = geometry.TwistStamped()
            twist.header.stamp.sec = int(r.choice([max(step - 2, 0), step + 10 ** 5, -3]))
            twist.twist.linear.x = float(r.choice([np.nan, 1e9, 0.5, -3.0, 1.0]))
            pub.publish(twist)
            twist = geometry.TwistStamped()  # the right step, but no grid move
            twist.header.stamp.sec = step
            twist.twist.linear.x = float(r.choice([7.0, 1.5, np.inf, np.nan]))
            pub.publish(twist)
        state = geometry.PoseArray()
        state.header.stamp.sec = step + int(r.integers(1, 3))
        state.poses = [geometry.Pose() for _ in range(int(r.integers(0, 7)))]
        if state.poses:
            state.poses[0].position.x = float(r.choice([0.5, np.nan, -1.0]))
        self.state.publish(state)
        self.sent += len(self.arrays) + 1 + 2 * len(self.moves) + 1


def test_malformed_messages_change_nothing(ros_context):
    """Thousands of bad messages on every input topic: no node dies, the run is the clean one."""
    steps = 800
    s = System(ros_context, 2, steps, seed=6)
    fuzz_node = rclpy.create_node('fuzzer', context=ros_context)
    fuzzer = Fuzzer(fuzz_node)
    s.executor.add_node(fuzz_node)
    s.nodes.append(fuzz_node)
    try:
        assert s.run(steps, timeout=120), f'{len(s.records)} of {steps} steps'
        assert fuzzer.sent > 10000
        assert s.records == core_records(2, steps, 6)
        for node in (s.world, s.trainer, *s.lcs.values()):
            assert node.dropped > 0, node.get_name()
    finally:
        s.close()


@pytest.mark.parametrize('exe, param', [
    ('lcs_1', 'lcs.max_size:=-1'), ('lcs_2', 'lcs.p_mutation:=1.5'),
    ('lcs_c', 'lcs.replacement:=nearest'), ('world', 'world.env_type:=9'),
    ('world', 'world.light_move_probability:=2.0'), ('trainer', 'trainer.reward:=-1.0'),
    ('lcs_1', 'lcs.c_bid:=abc')])
def test_invalid_parameter_at_start(exe, param):
    """One clear line naming the parameter, a non-zero exit, no traceback."""
    proc = subprocess.run([os.path.join(BIN, exe), '--ros-args', '-p', param],
                          capture_output=True, text=True, timeout=timeout(30))
    name = param.split(':=')[0].split('.')[-1]
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and name in lines[0] and 'Traceback' not in proc.stderr, lines


def test_invalid_parameter_at_run_time_is_refused(ros_context):
    """ros2 param set with a bad value: refused with a reason, nothing changes."""
    node = make_node('lcs_1', context=ros_context)
    try:
        before = node.lcs.system.params
        result = node.set_parameters([Parameter('lcs.p_mutation', value=1.5)])[0]
        assert not result.successful and 'p_mutation' in result.reason
        assert node.lcs.system.params == before
        assert node.get_parameter('lcs.p_mutation').value == before.p_mutation
        result = node.set_parameters([Parameter('lcs.p_mutation', value=0.05)])[0]
        assert result.successful and node.lcs.system.params.p_mutation == 0.05
    finally:
        node.destroy_node()


@pytest.mark.parametrize('content', ['{"format": "rmlgs_ros.classifier_system/1", "rul',
                                     '', '{"format": "other"}'])
def test_corrupt_checkpoint_starts_fresh_and_says_so(ros_context, tmp_path, content):
    """A corrupt or truncated checkpoint is refused: the node starts with a fresh store."""
    path = tmp_path / 'lcs_1.json'
    path.write_text(content)
    node = make_node('lcs_1', context=ros_context, cli_args=[
        '--ros-args', '-p', f'checkpoint.path:={path}', '-p', 'checkpoint.resume:=true'])
    try:
        assert node.lcs.system.size == Params().initial_size
        assert node.last_step == -1
    finally:
        node.destroy_node()


def test_bad_rules_file_at_run_time_keeps_the_store(ros_context, tmp_path):
    """Setting rules_file to a store for other bit lengths is refused; the store is unchanged."""
    node = make_node('lcs_1', context=ros_context)
    other = make_node('lcs_c', context=ros_context)  # 5-bit conditions, 1-bit actions
    try:
        other.save(str(tmp_path / 'lcs_c.json'))
        before = json.dumps(node.lcs.system.state())
        result = node.set_parameters([Parameter('rules_file', value=str(tmp_path / 'lcs_c.json'))])
        assert not result[0].successful
        assert json.dumps(node.lcs.system.state()) == before
        node.save(str(tmp_path / 'lcs_1.json'))
        result = node.set_parameters([Parameter('rules_file', value=str(tmp_path / 'lcs_1.json'))])
        assert result[0].successful
    finally:
        node.destroy_node()
        other.destroy_node()


def test_a_node_that_cannot_start_is_named(tmp_path):
    """A node that exits before the run begins: the supervisor names it and exits non-zero."""
    import yaml
    params = tmp_path / 'bad.yaml'
    with open(os.path.join(os.path.dirname(__file__), '..', 'config', 'rmlgs.yaml')) as f:
        config = yaml.safe_load(f)
    config['/**/lcs_2']['ros__parameters']['lcs.max_size'] = -5
    params.write_text(yaml.safe_dump(config))
    proc, tag = supervisor(tmp_path / 'runs', '--steps', '100', '--params-file', str(params),
                           '--discovery-timeout', '20')
    out = finish(proc, tmp_path / 'runs', 60)
    assert proc.returncode == 1
    assert 'lcs_2 exited 2: ' in out and 'lcs.max_size' in out, out
    assert 'restart' not in out  # a bad parameter would fail again: not restarted
    assert leftovers(tag) == []


def test_a_node_that_crashes_before_the_run_begins_is_restarted(tmp_path):
    """LCS-2 dies of SIGSEGV at its first start: it is restarted and the run is complete."""
    bin_dir = tmp_path / 'bin'  # the supervisor runs the nodes beside it: LCS-2 crashes once
    bin_dir.mkdir()
    for name in ('supervisor', *NODES):
        if name != 'lcs_2':
            (bin_dir / name).symlink_to(os.path.join(BIN, name))
    crashing = bin_dir / 'lcs_2'
    crashing.write_text(f'#!/bin/sh\nif [ ! -e "$0.crashed" ]; then touch "$0.crashed"; '
                        f'kill -SEGV $$; fi\nexec {os.path.join(BIN, "lcs_2")} "$@"\n')
    crashing.chmod(0o755)
    steps = 150
    proc, tag = supervisor(tmp_path / 'runs', '--steps', str(steps), '--no-figures',
                           bin_dir=str(bin_dir))
    out = finish(proc, tmp_path / 'runs', 120)
    assert proc.returncode == 0, f'{out}\n{diagnosis(tmp_path / "runs", proc)}'
    assert 'lcs_2 died (exit -11) at step 0' in out
    folder = next((tmp_path / 'runs').iterdir())
    assert [int(r['step']) for r in rows_of(folder, 'steps.csv')] == list(range(steps))
    events = rows_of(folder, 'events.csv')
    assert [(e['node'], e['event']) for e in events] == [('lcs_2', 'died'), ('lcs_2', 'restarted')]
    assert leftovers(tag) == []


HUNG_TEARDOWN = """
import sys, time
import rclpy.context
from rmlgs_ros.supervisor import cli, run
rclpy.context.Context.try_shutdown = lambda self: time.sleep(600)  # the middleware deadlocks
run.TEARDOWN_GRACE = 1.0
sys.exit(cli.main(['supervisor', *sys.argv[1:]]))
"""


def test_a_supervisor_whose_middleware_hangs_at_the_end_reports_and_ends(tmp_path):
    """Its shutdown never returns (a Fast DDS deadlock): the report is whole, and it ends."""
    proc = subprocess.Popen(
        [sys.executable, '-c', HUNG_TEARDOWN, '--isolated', '--in-process', '--steps', '50',
         '--no-figures', '--progress', '0', '--report-dir', str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=timeout(120))
    finally:
        proc.kill()
    assert proc.returncode == 1 and 'Timeout' in err, (proc.returncode, out, err)
    assert 'RMLGS run: env type 1, 50/50 steps' in out, out  # printed before the teardown
    with open(next(tmp_path.glob('*/summary.json'))) as f:
        summary = json.load(f)
    assert summary['steps_done'] == 50 and summary['failure'] is None
