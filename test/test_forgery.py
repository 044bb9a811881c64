"""Issue 10's forged, stale and future messages (env type 4, seed 1): they change nothing."""

import json

from conftest import core_records, System
import pytest
import rclpy
from rmlgs_ros import contract as c
from rmlgs_ros.conversions import (bits_from_ros, bits_to_ros, episode_to_ros, MAX_STEP,
                                   performance_to_ros)
from rmlgs_ros.monitor import Monitor
from rmlgs_ros.report.writer import RunReport
from std_msgs.msg import String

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
            assert all(step < STEPS for step in lcs._observed)
        assert s.lcs['lcs_c'].dropped > 0
        assert s.world.resends == 0  # it cost no resend (no wait of resend_timeout)
    finally:
        s.close()


GOOD = {'step': 0, 'goal': [10, 10], 'light': [3, 4], 'robots': [[0, 0]], 'active': 0,
        'observation': '01100', 'lcs_c_action': '0', 'lcs': 'lcs_1', 'action': '1100',
        'lcs_c_reward': 3.0, 'lcs_reward': 3.0, 'lcs_c_correct': True, 'lcs_correct': True}


@pytest.fixture
def monitor(ros_context, tmp_path):
    """Yield a monitor writing a report in a temporary folder."""
    report = RunReport(str(tmp_path / 'run'), {})
    node = Monitor(report, context=ros_context)
    yield node
    report.finish({})
    node.destroy_node()


def feed(monitor, record):
    """Hand the monitor one step_record message."""
    monitor.on_record(String(data=record if isinstance(record, str) else json.dumps(record)))


def test_monitor_refuses_bad_records_and_never_crashes(monitor):
    """Fields missing, wrong types, inconsistent, out of order: refused and counted."""
    bad = [
        'garbage', '[1, 2]', '{"step": 0}', {k: v for k, v in GOOD.items() if k != 'robots'},
        {**GOOD, 'robots': 5}, {**GOOD, 'step': -1}, {**GOOD, 'step': 2 ** 40},
        {**GOOD, 'observation': '0110'}, {**GOOD, 'observation': '01000'},  # not the direction
        {**GOOD, 'lcs': 'lcs_2'}, {**GOOD, 'lcs_correct': False},  # not the verdict
        {**GOOD, 'lcs_reward': float('nan')}, {**GOOD, 'active': True}, {**GOOD, 'extra': 1},
        {**GOOD, 'light': [3.5, 4]}, '{"step": ' * 5000,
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
    for step in range(5, 200):
        feed(monitor, {**GOOD, 'step': step})
    assert monitor.steps == 0 and monitor.refused == 195
    for step in range(3):
        feed(monitor, {**GOOD, 'step': step})
        feed(monitor, {**GOOD, 'step': step})
    assert monitor.steps == 3 and monitor.program.performance['lcs_c'].total == 3


def test_episode_count_waits_for_the_worlds_last_word(monitor):
    """The monitor is drained only once the world's 'stopped' episode came after the others."""
    for step in range(3):
        feed(monitor, {**GOOD, 'step': step})
    monitor.on_performance(performance_to_ros(2, monitor.program.summary()))
    monitor.on_episode(episode_to_ros(0, 'caught', 2, 1))
    assert not monitor.drained(3)  # the last step may still end an episode
    monitor.on_episode(episode_to_ros(2, 'goal', 1, 2))  # not the next episode: refused
    monitor.on_episode(episode_to_ros(1, 'goal', 1, 2))
    monitor.on_episode(episode_to_ros(2, 'stopped', 0, 2))
    assert monitor.drained(3)
    assert (monitor.program.episodes, monitor.program.caught) == (2, 1)
