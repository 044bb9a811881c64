"""The step loop against next-step forgeries, floods and lost messages (env type 4, seed 1)."""

import csv
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from types import SimpleNamespace

from helpers import (core_records, core_rows, finish, report_rows, spin_until, supervisor,
                     System, timeout)
import pytest
import rclpy
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rmlgs_ros import contract as c
from rmlgs_ros.conversions import (applied_from_ros, applied_to_ros, bits_from_ros, bits_to_ros,
                                   MAX_STEP, move_to_ros, reward_from_ros, state_to_ros,
                                   step_done_from_ros, step_done_to_ros)
from rmlgs_ros.nodes.factory import make_node
from rmlgs_ros.nodes.parameters import ConfigError
from rmlgs_ros.report.writer import RunReport
from rmlgs_ros.supervisor.grants import Grant
from rmlgs_ros.supervisor.monitor import Monitor, RECORD_DEPTH
from rmlgs_ros.supervisor.run import Run
from std_msgs.msg import MultiArrayDimension, MultiArrayLayout, String

STEPS = 300


def attacked(ros_context, make, steps=STEPS):
    """Return a System and its attacking node (``make(node)`` sets the attack up)."""
    s = System(ros_context, 4, steps, seed=1)
    node = rclpy.create_node('attacker', context=ros_context)
    attack = make(node)
    s.executor.add_node(node)
    s.nodes.append(node)
    return s, attack


class DoneForger:
    """
    A step_done for the next step, before the world sent it, after each genuine step_done.

    Or (``early``) as soon as the world applied a step: one for that step, then the next.
    """

    def __init__(self, node, early=False):
        self.pub = c.advertise(node, c.STEP_DONE)
        self.heard, self.forged = {}, set()
        c.subscribe(node, c.STEP_DONE, self.on_done)
        if early:
            c.subscribe(node, c.APPLIED, self.on_applied)

    def on_applied(self, msg):
        step = applied_from_ros(msg)[0]
        if step + 1 not in self.forged:
            self.forged.add(step + 1)
            for forged in (step, step + 1):
                self.pub.publish(step_done_to_ros(forged))

    def on_done(self, msg):
        step = step_done_from_ros(msg)
        count = self.heard[step] = self.heard.get(step, 0) + 1
        genuine = count == (2 if step in self.forged else 1)  # its own forgery comes first
        if genuine and step + 1 not in self.forged:
            self.forged.add(step + 1)
            self.pub.publish(step_done_to_ros(step + 1))


@pytest.mark.parametrize('early', [False, True], ids=['after_step_done', 'after_applied'])
def test_a_forged_step_done_for_the_next_step_changes_nothing(ros_context, early):
    """
    The run is the clean one: no node takes a step as recorded before the world sent it.

    Sent as soon as the world applied a step, the forgery makes the world send the next step
    before the trainer recorded this one: what comes for it is kept until it is pending.
    """
    s, forger = attacked(ros_context, lambda node: DoneForger(node, early))
    early = []  # (node, step) taken as recorded while the world had not sent that step
    for name, lcs in s.lcs.items():
        note = lcs.recorded.note

        def noting(step, name=name, note=note):
            moved = note(step)
            if moved and step > s.world._sent_step:
                early.append((name, step))
            return moved
        lcs.recorded.note = noting
    try:
        assert s.run(STEPS, timeout=120), f'{len(s.records)} of {STEPS} steps'
        assert len(forger.forged) >= STEPS - 1
        assert s.records == core_records(4, STEPS, 1)
        assert early == []
    finally:
        s.close()


class ObservationForger:
    """Once LCS-C is rewarded for a step (every fifth), an observation of the next step."""

    def __init__(self, node):
        self.pub = c.advertise(node, c.OBSERVATION)
        self.world, self.sent = {}, set()
        c.subscribe(node, c.OBSERVATION, self.on_observation)
        c.subscribe(node, c.lcs_topic('lcs_c', 'reward'), self.on_reward)

    def on_observation(self, msg):
        step, bits = bits_from_ros(msg, 5)
        self.world.setdefault(step, bits)

    def on_reward(self, msg):
        step = reward_from_ros(msg, 1e6)[0]
        if step % 5 or step in self.sent or step not in self.world:
            return
        self.sent.add(step)
        inverted = ''.join('1' if b == '0' else '0' for b in self.world[step])
        self.pub.publish(bits_to_ros(step + 1, inverted))


def test_a_forged_observation_for_the_next_step_changes_nothing(ros_context):
    """LCS-C answered and was rewarded: a forged next step is held, and the world's one taken."""
    s, forger = attacked(ros_context, ObservationForger)
    try:
        assert s.run(STEPS, timeout=120), f'{len(s.records)} of {STEPS} steps'
        assert len(forger.sent) >= STEPS // 5 - 1
        assert s.records == core_records(4, STEPS, 1)
    finally:
        s.close()


class RecordForger:
    """After each genuine record, a whole one of the next step: another run's (seed 2)."""

    def __init__(self, node):
        self.pub = c.advertise(node, c.STEP_RECORD)
        self.other = core_records(4, STEPS + 1, 2)
        self.seen, self.sent = set(), 0
        c.subscribe(node, c.STEP_RECORD, self.on_record)

    def on_record(self, msg):
        if msg.data in self.seen:
            return  # its own, or a repeat
        self.seen.add(msg.data)
        step = json.loads(msg.data)['step'] + 1
        forged = json.dumps({**self.other[step], 'step': step})
        self.seen.add(forged)
        self.sent += 1
        self.pub.publish(String(data=forged))


def test_a_forged_record_for_the_next_step_is_refused(ros_context, tmp_path):
    """The monitor's report holds only what the world did: the forgeries are refused, counted."""
    s, forger = attacked(ros_context, RecordForger)
    report = RunReport(str(tmp_path / 'run'), {})
    monitor = Monitor(report, context=ros_context)
    s.executor.add_node(monitor)
    s.nodes.append(monitor)
    try:
        assert spin_until(s.executor, lambda: monitor.steps >= STEPS, 120), monitor.steps
        report.finish({})
        with open(tmp_path / 'run' / 'steps.csv', newline='') as f:
            rows = list(csv.reader(f))[1:]
        assert rows == core_rows(4, STEPS, 1)
        assert forger.sent >= STEPS and monitor.refused_records >= STEPS - 1
        assert monitor.disagreements == 0
    finally:
        s.close()


class Flooder:
    """From the step_done of step ``AT`` (or the first heard after it) on, 50,000 messages."""

    AT, COUNT = 100, 50_000

    def __init__(self, node, topic):
        self.topic, self.sent, self.thread = topic, 0, None
        self.pub = c.advertise(node, topic)
        c.subscribe(node, c.STEP_DONE, self.on_done)

    def on_done(self, msg):
        step = step_done_from_ros(msg)
        if step >= self.AT and self.thread is None:
            self.AT = step  # the flood's past, next and far steps are around it
            self.thread = threading.Thread(target=self.flood, daemon=True)
            self.thread.start()

    def flood(self):
        """Publish every message, from its own thread, while the executor runs the step loop."""
        steps = (0, self.AT, self.AT + 1, self.AT + 1000, MAX_STEP)  # past, next, far, maximal
        while self.sent < self.COUNT:
            step = steps[self.sent % len(steps)]
            try:
                self.pub.publish(step_done_to_ros(step) if self.topic == c.STEP_DONE
                                 else String(data=json.dumps({'step': step})))
            except _rclpy.RCLError:  # the middleware's queue is full (a busy machine): again
                time.sleep(0.001)
                continue
            self.sent += 1


@pytest.mark.parametrize('topic', [c.STEP_DONE, c.STEP_RECORD])
def test_a_flood_leaves_the_run_as_clean(ros_context, tmp_path, topic):
    """
    A flood pushes genuine messages out of the readers' queues: they are sent again.

    The monitor lets the world run 30 steps past its records (its grant): a record it lost
    holds the world there, and the world's resend has the trainer send its last records again.
    """
    s, flooder = attacked(ros_context, lambda node: Flooder(node, topic))
    report = RunReport(str(tmp_path / 'run'), {})
    monitor = Monitor(report, context=ros_context)
    grant = Grant(monitor, 0, window=30, every=5)
    monitor.create_timer(0.01, lambda: grant.update(monitor.steps))
    s.executor.add_node(monitor)
    s.nodes.append(monitor)
    try:
        assert spin_until(s.executor, lambda: monitor.steps >= STEPS, 240), monitor.steps
        assert s.run(STEPS, timeout=60), f'{len(s.records)} of {STEPS} steps'
        flooder.thread.join(timeout(60))
        assert flooder.sent == Flooder.COUNT
        assert s.records == core_records(4, STEPS, 1)
        report.finish({})
        with open(tmp_path / 'run' / 'steps.csv', newline='') as f:
            assert list(csv.reader(f))[1:] == core_rows(4, STEPS, 1)
    finally:
        s.close()


def lose_once(node, topic, at, lost):
    """Make ``node`` lose the first message of step ``at`` on ``topic`` (as a flood would)."""
    (sub,) = [x for x in node.subscriptions if x.topic_name.endswith('/' + topic)]
    callback = sub.callback

    def losing(msg):
        if msg.data[0] == at and (node.get_name(), topic) not in lost:
            lost.add((node.get_name(), topic))
            return None
        return callback(msg)
    sub.callback = losing


@pytest.mark.parametrize('who', ['world', 'lcs_c', 'lcs_1', 'lcs_2', 'all'])
def test_a_lost_step_done_is_sent_again(ros_context, who):
    """Whoever loses a step_done, the step loop sends it again: the run is the clean one."""
    s = System(ros_context, 4, STEPS, seed=1)
    nodes = {'world': s.world, **s.lcs}
    lost = set()
    for i, name in enumerate(nodes if who == 'all' else [who]):
        lose_once(nodes[name], c.STEP_DONE, 50 + 30 * i, lost)
    try:
        assert s.run(STEPS, timeout=120), f'{len(s.records)} of {STEPS} steps'
        assert len(lost) == (len(nodes) if who == 'all' else 1)
        assert s.records == core_records(4, STEPS, 1)
    finally:
        s.close()


def test_a_record_the_monitor_lost_is_sent_again(ros_context, tmp_path):
    """The monitor loses record 100: its grant holds the world, whose resend brings it again."""
    s = System(ros_context, 4, STEPS, seed=1)
    report = RunReport(str(tmp_path / 'run'), {})
    monitor = Monitor(report, context=ros_context)
    grant = Grant(monitor, 0, window=30, every=5)
    monitor.create_timer(0.01, lambda: grant.update(monitor.steps))
    (sub,) = [x for x in monitor.subscriptions if x.topic_name.endswith('/' + c.STEP_RECORD)]
    callback, lost = sub.callback, []

    def losing(msg):
        if json.loads(msg.data)['step'] == 100 and not lost:
            return lost.append(msg)
        return callback(msg)
    sub.callback = losing
    s.executor.add_node(monitor)
    s.nodes.append(monitor)
    try:
        assert spin_until(s.executor, lambda: monitor.steps >= STEPS, 120), monitor.steps
        assert len(lost) == 1
        report.finish({})
        with open(tmp_path / 'run' / 'steps.csv', newline='') as f:
            assert list(csv.reader(f))[1:] == core_rows(4, STEPS, 1)
    finally:
        s.close()


def test_asking_again_beside_a_flooders_kept_records_brings_the_oldest(ros_context, tmp_path):
    """
    A busy monitor asking again keeps all it gets, the oldest (the one it lost) among them.

    A new subscription gets the trainer's and a flooder's last 1000 records at once.
    """
    nodes = [rclpy.create_node(n, context=ros_context) for n in ('trainer', 'attacker')]
    trainer, attacker = (c.advertise(n, c.STEP_RECORD) for n in nodes)
    for step in range(1000):
        trainer.publish(String(data=json.dumps({'step': step})))
        attacker.publish(String(data=json.dumps({'step': 1100})))
    monitor = Monitor(RunReport(str(tmp_path / 'run'), {}), context=ros_context)
    heard = set()
    monitor.on_record = lambda msg: heard.add(json.loads(msg.data)['step'])
    monitor._subscribe(c.STEP_RECORD, monitor.on_record, RECORD_DEPTH)
    time.sleep(2)  # busy: both histories arrive before the monitor takes any
    executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    for node in (*nodes, monitor):
        executor.add_node(node)
    try:
        assert spin_until(executor, lambda: set(range(1000)) <= heard, 60), sorted(heard)[:3]
    finally:
        for node in (*nodes, monitor):
            node.destroy_node()


def test_the_layout_message_names_the_size():
    """A layout of the right label and the wrong size is refused, naming both sizes."""
    msg = step_done_to_ros(3)
    msg.layout = MultiArrayLayout(dim=[MultiArrayDimension(label='step', size=2, stride=2)])
    with pytest.raises(ValueError, match=r"\('step', 2\).*\('step', 1\)"):
        step_done_from_ros(msg)


class FullDisk:
    """A journal on a full disk."""

    def append(self, data):
        raise OSError(28, 'No space left on device')

    def close(self):
        pass


def test_a_full_disk_ends_the_node_between_two_spins(ros_context):
    """A callback that cannot write its checkpoint raises nothing (no FATAL line), notes it."""
    node = make_node('world', context=ros_context)
    try:
        node.journal, node.started = FullDisk(), True
        (sub, *_) = [s for s in node.subscriptions if s.topic_name.endswith('/cmd_move')]
        sub.callback(move_to_ros(0, (1, 0), 1))
        assert isinstance(node.failure, OSError) and node.failure.errno == 28
        step = node.world.step
        sub.callback(move_to_ros(step, (1, 0), 1))  # no callback after it
        assert node.world.step == step
    finally:
        node.destroy_node()


def test_a_stopped_node_is_not_responding_not_gone():
    """At the stall timeout, a node off the graph whose process is alive is named so."""
    run = Run.__new__(Run)
    run.args = SimpleNamespace(stall_timeout=1.0)
    run.monitor = SimpleNamespace(last_record_at=0.0, steps=5)
    run._gone = lambda: ['world', 'trainer']
    run.processes = {'world': SimpleNamespace(popen=object(), returncode=None),
                     'trainer': SimpleNamespace(popen=object(), returncode=-9)}
    expected = 'no step for 1 s at step 5; not responding: world; gone: trainer'
    assert run._on_stall(100.0) == expected


@pytest.mark.parametrize('name', ['world', 'trainer'])
def test_a_journal_behind_the_run_stops_it_in_one_line(ros_context, tmp_path, name):
    """
    A journal far behind the run's records (checkpoint.run_step) is refused, naming both steps.

    The supervisor says how far the records are when it restarts a world or a trainer.
    """
    path = tmp_path / f'{name}.jsonl'
    s = System(ros_context, 4, 40, seed=1, args=[
        '-p', f'{name}:checkpoint.path:={path}'])
    try:
        assert s.run(40), f'{len(s.records)} of 40 steps'
    finally:
        s.close()
    args = ['--ros-args', '-p', 'seed:=1', '-p', 'world.env_type:=4', '-p',
            f'checkpoint.path:={path}', '-p', 'checkpoint.resume:=true']
    for run_step, refused in ((41, False), (340, True)):
        try:
            node = make_node(name, context=ros_context,
                             cli_args=[*args, '-p', f'checkpoint.run_step:={run_step}'])
        except ConfigError as e:
            assert refused and 'the run is at step 340' in str(e) and '\n' not in str(e), e
            assert f'{name}: resumed at step 4' in str(e), e
        else:
            assert not refused
            node.close()
            node.destroy_node()


def step_messages(record: dict) -> dict:
    """Return the messages of a recorded step: the world's, then LCS-C's and the mover's action."""
    step = record['step']
    state = {k: record[k] for k in ('goal', 'light', 'robots')}
    applied = {k: record[k] for k in ('applied', 'robot_after', 'light_after')}
    return {'world': [('on_observation', bits_to_ros(step, record['observation'])),
                      ('on_state', state_to_ros(step, state)),
                      ('on_applied', applied_to_ros(step, applied))],
            'lcs': [('lcs_c', bits_to_ros(step, record['lcs_c_action'])),
                    (record['lcs'], bits_to_ros(step, record['action']))]}


def test_the_trainer_keeps_what_comes_for_the_step_after_its_pending_one(ros_context):
    """
    A world sent on early (a step_done forged for a step it applied) and LCS-C ahead of it.

    Step 1's messages come while the trainer waits for step 0's applied: kept, and taken once
    step 1 is pending, so step 1 is recorded as the world and the LCSs did it. An LCS's message
    for step 1 before the world was heard sending it is dropped.
    """
    records = core_records(1, 2, 0)
    steps = [step_messages(r) for r in records]
    trainer = make_node('trainer', context=ros_context)
    sent = []
    trainer.record_pub.publish = lambda msg: sent.append(json.loads(msg.data))
    try:
        for name, msg in steps[0]['world'][:2]:
            getattr(trainer, name)(msg)
        for name, msg in steps[0]['lcs']:
            trainer.on_action(name, msg)
        forged = '1' if records[1]['lcs_c_action'] == '0' else '0'
        trainer.on_action('lcs_c', bits_to_ros(1, forged))  # the world has not sent step 1
        assert trainer.dropped == 1
        for name, msg in steps[1]['world'][:2]:  # the world went on early
            getattr(trainer, name)(msg)
        for name, msg in steps[1]['lcs']:
            trainer.on_action(name, msg)
        trainer.on_applied(steps[0]['world'][2][1])
        assert trainer.recorded == 0
        trainer.on_applied(steps[1]['world'][2][1])
        assert trainer.recorded == 1 and trainer.dropped == 1 and sent == records
    finally:
        trainer.destroy_node()


ATTACKER = """
import os
import signal
import sys
import rclpy
from rclpy.signals import SignalHandlerOptions
sys.path.insert(0, sys.argv[1])
import test_lost_messages as t
from rmlgs_ros import contract as c
attack = None
# Ctrl-C is a KeyboardInterrupt wherever it comes, even where SIGINT was ignored when the
# process started (a background job of a non-interactive shell): Python's own handler, not
# rclpy's, which shuts the context down and makes the next spin fail with another error.
signal.signal(signal.SIGINT, signal.default_int_handler)
try:
    rclpy.init(args=sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('attacker')
    attack = {'done_next': lambda: t.DoneForger(node),
              'flood_done': lambda: t.Flooder(node, c.STEP_DONE),
              'flood_record': lambda: t.Flooder(node, c.STEP_RECORD)}[sys.argv[2]]()
    while True:
        rclpy.spin_once(node, timeout_sec=0.1)
except KeyboardInterrupt:  # say what it sent, and go: the middleware's teardown can wait long
    print(getattr(attack, 'sent', None) or len(getattr(attack, 'forged', ())), flush=True)
    os._exit(0)  # for a flood's unacknowledged messages on a busy machine (it has no files)
"""


@pytest.mark.parametrize('attack', ['done_next', 'flood_done', 'flood_record'])
def test_an_attacker_process_leaves_a_supervised_run_as_clean(tmp_path, attack):
    """
    An attacker in its own process, in the run's domain: the report is the clean run's.

    A next-step step_done after each genuine one; 50,000 step_done; 50,000 step_record. The
    supervised run is the pure core's step for step (as a clean one is).
    """
    steps = 1500
    proc, _ = supervisor(tmp_path, '--env-type', '4', '--seed', '1', '--steps', str(steps),
                         '--no-figures')
    first = proc.stdout.readline()  # supervisor: domain D, namespace NS, ...
    domain, namespace = re.search(r'domain (\d+), namespace (\S+),', first).groups()
    env = {**os.environ, 'ROS_DOMAIN_ID': domain, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    attacker = subprocess.Popen(
        [sys.executable, '-c', ATTACKER, os.path.dirname(__file__), attack, '--ros-args', '-r',
         f'__ns:={namespace}'], env=env, stdout=subprocess.PIPE, text=True,
        start_new_session=True)
    try:
        out = finish(proc, tmp_path, 300)
    finally:
        os.killpg(attacker.pid, signal.SIGINT)
        sent = attacker.communicate(timeout=timeout(30))[0]
    assert proc.returncode == 0, first + out
    assert int(sent) >= (Flooder.COUNT if attack.startswith('flood') else steps // 2), sent
    _, rows = report_rows(tmp_path)
    assert rows == core_rows(4, steps, 1)
