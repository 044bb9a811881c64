"""Forged, stale and future messages (env type 4, seed 1): they change nothing."""

import csv
import json

from helpers import core_records, spin_until, System
import pytest
import rclpy
from rmlgs_ros import contract as c
from rmlgs_ros.conversions import (applied_from_ros, bits_from_ros, bits_to_ros, grant_to_ros,
                                   MAX_STEP, move_to_ros, state_to_ros)
from rmlgs_ros.core.experiment import Experiment
from rmlgs_ros.core.record import APPLIED_FIELDS
from rmlgs_ros.core.roles import move_and_cells
from rmlgs_ros.core.world import move_of, sense, WorldConfig
from rmlgs_ros.report.writer import RunReport, step_row
from rmlgs_ros.supervisor.monitor import AHEAD, Monitor
from std_msgs.msg import String, UInt32MultiArray

STEPS, ATTACK_AT = 400, 100


class Attacker:
    """Sends forged observations when the world's observation of a given step goes out."""

    def __init__(self, node, attack):
        self.attack, self.last, self.sent = attack, -1, 0
        self.pub = c.advertise(node, c.OBSERVATION)
        self.timer = None
        self.node = node
        c.subscribe(node, c.OBSERVATION, self.on_observation)

    def on_observation(self, msg):
        step, bits = bits_from_ros(msg, 5)
        if step != self.last + 1:
            return  # its own, or a resend
        self.last = step
        if step != ATTACK_AT:
            return
        if self.attack == 'far_back_to_back':
            for _ in range(2):
                self.pub.publish(bits_to_ros(MAX_STEP, '00000'))
        elif self.attack == 'far_50ms_apart':
            self.pub.publish(bits_to_ros(MAX_STEP, '00000'))
            self.timer = self.node.create_timer(0.05, self.again)
        elif self.attack == 'next_step_inverted':
            inverted = ''.join('1' if b == '0' else '0' for b in bits)
            for _ in range(5):
                self.pub.publish(bits_to_ros(step + 1, inverted))
        self.sent += 1

    def again(self):
        self.pub.publish(bits_to_ros(MAX_STEP, '00000'))
        self.timer.cancel()


@pytest.mark.parametrize('attack', ['far_back_to_back', 'far_50ms_apart', 'next_step_inverted'])
def test_forged_observations_change_nothing(ros_context, attack):
    """The run is the clean one, no node keeps the forged step, and no step is re-sent."""
    s = System(ros_context, 4, STEPS, seed=1)
    node = rclpy.create_node('attacker', context=ros_context)
    attacker = Attacker(node, attack)
    s.executor.add_node(node)
    s.nodes.append(node)
    try:
        assert s.run(STEPS, timeout=120), f'{len(s.records)} of {STEPS} steps'
        assert attacker.sent == 1
        assert s.records == core_records(4, STEPS, 1)
        for lcs in s.lcs.values():
            assert lcs.last_step < STEPS and lcs.recorded.last < STEPS
            assert all(step < STEPS for step in getattr(lcs, '_observed', ()))  # a mover's
        assert s.lcs['lcs_c'].dropped > 0
        assert s.world.resends == 0  # it cost no resend (no wait of resend_timeout)
    finally:
        s.close()


GOOD = {'step': 0, 'goal': [10, 10], 'light': [3, 4], 'robots': [[0, 0]], 'active': 0,
        'observation': '01100', 'lcs_c_action': '0', 'lcs': 'lcs_1', 'action': '1100',
        'applied': [1, 1], 'robot_after': [1, 1], 'light_after': [3, 4],
        'lcs_c_reward': 3.0, 'lcs_reward': 3.0, 'lcs_c_correct': True, 'lcs_correct': True}


@pytest.fixture
def monitor(ros_context, tmp_path):
    """Yield a monitor writing a report in a temporary folder."""
    report = RunReport(str(tmp_path / 'run'), {})
    node = Monitor(report, context=ros_context)
    yield node
    report.finish({})
    node.destroy_node()


def feed(monitor, record, world=True):
    """Hand the monitor one step_record message (``world``: and its step's world messages)."""
    if world and isinstance(record, dict) and {'step', 'observation', 'applied'} <= set(record):
        step = record['step']
        monitor.world.add(step, 'observation', record['observation'])
        monitor.world.add(step, 'state', {k: record.get(k) for k in ('goal', 'light', 'robots')})
        monitor.world.add(step, 'applied', {k: record.get(k) for k in APPLIED_FIELDS})
    monitor.on_record(String(data=record if isinstance(record, str) else json.dumps(record)))


def test_monitor_refuses_a_record_not_made_of_the_worlds_messages(monitor):
    """A whole, consistent record whose step the world made otherwise is refused, counted."""
    feed(monitor, {**GOOD, 'light': [3, 5]}, world=False)  # nothing of the world yet: held
    assert monitor.steps == 0 and monitor.refused == 0
    feed(monitor, GOOD)  # the world's messages come, and the genuine record
    assert monitor.steps == 1 and monitor.refused == monitor.refused_records == 1


def test_monitor_refuses_bad_records_and_never_crashes(monitor):
    """Fields missing, wrong types, inconsistent, out of order: refused and counted."""
    bad = [
        'garbage', '[1, 2]', '{"step": 0}', {k: v for k, v in GOOD.items() if k != 'robots'},
        {**GOOD, 'robots': 5}, {**GOOD, 'step': -1}, {**GOOD, 'step': 2 ** 40},
        {**GOOD, 'observation': '0110'}, {**GOOD, 'observation': '01000'},  # not the direction
        {**GOOD, 'lcs': 'lcs_2'}, {**GOOD, 'lcs_correct': False},  # not the verdict
        {**GOOD, 'lcs_reward': float('nan')}, {**GOOD, 'active': True}, {**GOOD, 'extra': 1},
        {**GOOD, 'light': [3.5, 4]}, '{"step": ' * 5000,
        {**GOOD, 'applied': [1, 2]}, {**GOOD, 'robot_after': [2, 1]},  # not what a world does
        {**GOOD, 'light_after': [5, 4]}, {**GOOD, 'applied': None},
    ]
    for record in bad:
        feed(monitor, record)
    assert monitor.steps == 0 and monitor.refused == len(bad)
    feed(monitor, GOOD)
    assert monitor.steps == 1
    feed(monitor, {**GOOD, 'step': 1, 'goal': [9, 9]})  # another goal than the previous record
    assert monitor.steps == 1


def test_monitor_takes_only_the_next_step(monitor):
    """Complete forged records for steps ahead never reach the report; repeats change nothing."""
    for step in range(5, AHEAD + 100):
        feed(monitor, {**GOOD, 'step': step})
    # Those of the next AHEAD steps wait for their turn (records can overtake the world's).
    assert monitor.steps == 0 and monitor.refused == len(range(AHEAD + 1, AHEAD + 100))
    feed(monitor, {'step': 7, 'pad': 'x' * 1_000_000})  # only whole ones wait: a bounded size
    assert monitor.refused == len(range(AHEAD + 1, AHEAD + 100)) + 1
    for step in range(3):
        feed(monitor, {**GOOD, 'step': step})
        feed(monitor, {**GOOD, 'step': step})
    assert monitor.steps == 3 and monitor.program.performance['lcs_c'].total == 3


def test_the_episodes_are_the_ones_the_records_end(monitor):
    """The monitor counts the episodes its records end, as the world did; it takes no message."""
    experiment = Experiment(WorldConfig(env_type=4), seed=1)
    ended = []
    for _ in range(300):
        record = experiment.step()
        if 'outcome' in record:  # the world's outcome (the pure core's record has it)
            ended.append((record.pop('outcome'), record['step']))
        feed(monitor, record)
    assert monitor.steps == 300 and monitor.refused == 0
    program = experiment.program
    assert program.episodes > 10
    assert (monitor.program.episodes, monitor.program.caught) == (program.episodes, program.caught)
    with open(monitor.report.path('episodes.csv')) as f:
        rows = list(csv.DictReader(f))
    assert [(r['outcome'], int(r['end_step'])) for r in rows] == ended
    assert not any(s.topic_name.endswith(c.EPISODE) for s in monitor.subscriptions)


MOVE_ATTACKS = (100, 150, 200, 250)


class MoveForger:
    """At each attacked step, sends a legal but wrong motion command as the observation comes."""

    def __init__(self, node):
        self.pub = c.advertise(node, c.lcs_topic('lcs_1', 'cmd_move'))
        self.last, self.forged = -1, {}
        c.subscribe(node, c.OBSERVATION, self.on_observation)

    def on_observation(self, msg):
        step, bits = bits_from_ros(msg, 5)
        if step != self.last + 1:
            return  # a resend
        self.last = step
        if step in MOVE_ATTACKS:  # two cells away from the light: no LCS's right answer
            (dx, dy), cells = move_of(bits[1:]), 2
            self.forged[step] = [-dx * cells, -dy * cells]
            self.pub.publish(move_to_ros(step, (-dx, -dy), cells))


def test_a_forged_move_is_in_the_report_as_the_applied_move(ros_context, tmp_path):
    """
    A wrong cmd_move for the pending step, applied by the world, is what steps.csv shows.

    Its row has the forged move as the applied one beside the LCS's own action, the monitor
    counts each such step as a disagreement, and every other row's applied move is what its
    action means. The run goes on, every step once.
    """
    s = System(ros_context, 4, STEPS, seed=1)
    report = RunReport(str(tmp_path / 'run'), {})
    monitor = Monitor(report, context=ros_context)
    node = rclpy.create_node('forger', context=ros_context)
    forger = MoveForger(node)
    for extra in (monitor, node):
        s.executor.add_node(extra)
        s.nodes.append(extra)
    try:
        assert s.run(STEPS, timeout=120), f'{len(s.records)} of {STEPS} steps'
        assert spin_until(s.executor, lambda: monitor.steps == STEPS, 10)
        report.finish({})
        with open(tmp_path / 'run' / 'steps.csv', newline='') as f:
            rows = list(csv.DictReader(f))
        assert [int(r['step']) for r in rows] == list(range(STEPS))
        expected = 0
        for row, record in zip(rows, s.records):
            assert [str(v) for v in step_row(record)] == list(row.values())
            applied = [int(row['applied_dx']), int(row['applied_dy'])]
            (dx, dy), cells = move_and_cells(row['lcs'], row['action'])
            step = int(row['step'])
            if step in MOVE_ATTACKS:
                assert applied == forger.forged[step], step  # what the world applied
                expected += applied != [dx * cells, dy * cells]
            else:
                assert applied == [dx * cells, dy * cells], step
        assert expected >= len(MOVE_ATTACKS) - 1  # the LCS rarely moves away from the light
        assert monitor.disagreements == expected
        clean = core_records(4, MOVE_ATTACKS[0], 1)  # the same run until the first forgery
        assert s.records[:MOVE_ATTACKS[0]] == clean
    finally:
        s.close()


class Granter:
    """The monitor's flow control: reader 0 lets the world run WINDOW steps past its records."""

    WINDOW = 30

    def __init__(self, node, system):
        self.pub = node.create_publisher(UInt32MultiArray, c.RECORDED, c.GRANT_QOS)
        self.system, self.granted = system, -1
        self.ticks, self.sent = 0, [-1, -1]  # what it had granted one and two ticks ago
        node.create_timer(0.01, self.grant)

    def grant(self):
        self.ticks += 1
        self.sent = [self.granted, self.sent[0]]
        allowed = len(self.system.records) + self.WINDOW
        if allowed > self.granted:
            self.granted = allowed
            self.pub.publish(grant_to_ros(0, allowed))

    def delivered(self) -> int:
        """Return the step it allowed two ticks ago or earlier: the world has that grant by now."""
        return self.sent[1]


def test_forged_small_grants_neither_hold_nor_slow_the_world(ros_context):
    """
    Grants of 0 for the real reader and for readers that are not there, again and again.

    The world honours only the readers it waits for (``recorders``) and a reader's window only
    grows, so the run is the clean one and goes at the pace of the real reader's grants: the
    world is never held at a step the real reader had allowed.
    """
    s = System(ros_context, 4, STEPS, seed=1)
    node = rclpy.create_node('granter', context=ros_context)
    granter = Granter(node, s)
    forger = node.create_publisher(UInt32MultiArray, c.RECORDED, c.GRANT_QOS)
    held = []
    world_held_back = s.world._held_back

    def watched():  # held back at a step the real reader had allowed: a forgery worked
        result = world_held_back()
        if result and s.world.world.step <= granter.delivered():
            held.append(s.world.world.step)
        return result
    s.world._held_back = watched

    def forge():
        for reader in (0, 1, 7, 2 ** 32 - 1):
            forger.publish(grant_to_ros(reader, 0))
    node.create_timer(0.005, forge)
    s.executor.add_node(node)
    s.nodes.append(node)
    try:
        assert s.run(STEPS, timeout=120), f'{len(s.records)} of {STEPS} steps'
        assert s.records == core_records(4, STEPS, 1)
        assert s.world._grants[0] >= STEPS and set(s.world._grants) == {0}
        assert held == []
        assert s.world.dropped > 0  # the readers that are not there
    finally:
        s.close()


class StateForger:
    """Sends forged world states for the next step as soon as the world's applied comes out."""

    FORGED = {'goal': (10, 10), 'light': (0, 19), 'robots': [(19, 0)]}

    def __init__(self, node, at):
        self.pub = c.advertise(node, c.WORLD_STATE)
        self.at, self.sent = at, set()
        c.subscribe(node, c.APPLIED, self.on_applied)

    def on_applied(self, msg):
        step = applied_from_ros(msg)[0]
        if step in self.at and step not in self.sent:
            self.sent.add(step)
            # Ahead of the world's own: the trainer records step k on this applied, then step
            # k + 1 is pending and this state is there first.
            for _ in range(30):
                self.forge(step + 1)

    def forge(self, step):
        """Publish one forgery for ``step``."""
        self.pub.publish(state_to_ros(step, self.FORGED))


def test_a_forged_state_for_the_next_step_changes_nothing(ros_context):
    """
    Forged world states that reach the trainer before the world's own change nothing.

    The trainer keeps the states of the pending step as candidates and takes the one the
    world's observation and applied move agree with: the run is the clean one, no resend.
    (Before, it took the first state: the world's own never matched it, and the run stalled.)
    """
    s = System(ros_context, 4, STEPS, seed=1)
    node = rclpy.create_node('forger', context=ros_context)
    forger = StateForger(node, (ATTACK_AT - 1, ATTACK_AT + 49, ATTACK_AT + 99))
    s.executor.add_node(node)
    s.nodes.append(node)
    try:
        assert s.run(STEPS, timeout=120), f'{len(s.records)} of {STEPS} steps'
        assert len(forger.sent) == 3
        assert s.records == core_records(4, STEPS, 1)
        assert s.world.resends == 0
    finally:
        s.close()


class PairForger(StateForger):
    """Sends, for the next step, a forged state and an observation that agrees with it."""

    def __init__(self, node, at):
        super().__init__(node, at)
        self.observation_pub = c.advertise(node, c.OBSERVATION)

    def forge(self, step):
        """Publish the forged state and its observation for ``step``."""
        super().forge(step)
        bits = '0' + sense(self.FORGED['robots'][0], self.FORGED['light'])
        self.observation_pub.publish(bits_to_ros(step, bits))


def test_a_forged_state_with_its_observation_changes_one_step_at_worst(ros_context):
    """
    A forged state and an observation that agrees with it, both ahead of the world's: no stall.

    The trainer may judge the step on the forged pair first, but only the world's state has an
    applied move that fits it: the record is the world's step (judged again against the world's
    observation), and the run goes on. The learners may have learnt from the forgery once.
    """
    s = System(ros_context, 4, STEPS, seed=1)
    node = rclpy.create_node('forger', context=ros_context)
    at = (ATTACK_AT - 1, ATTACK_AT + 49, ATTACK_AT + 99)
    forger = PairForger(node, at)
    s.executor.add_node(node)
    s.nodes.append(node)
    try:
        assert s.run(STEPS, timeout=120), f'{len(s.records)} of {STEPS} steps'
        assert len(forger.sent) == 3
        assert [r['step'] for r in s.records] == list(range(STEPS))
        for r in s.records:
            robot = r['robots'][r['active']]
            assert r['observation'][1:] == sense(robot, r['light'])  # the world's own
            assert (r['light'], r['robots']) != ([0, 19], [[19, 0]]), r
    finally:
        s.close()
