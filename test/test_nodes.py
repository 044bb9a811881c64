"""Integration tests: the five nodes spun in one process, on a private context and domain."""

from conftest import best_rule, core_records
import pytest
import rclpy
from rmlgs_ros.core.protocol import parse_performance
from rmlgs_ros.core.world import move_of
from rmlgs_ros.nodes.common import LCS_NAMES, OBSERVATION, STEP_QOS
from std_msgs.msg import String

BUDGET = 3000  # steps after which every LCS is at 100% on its last-fifty block (seed 0)
SEED = 0
DIRECTIONS = ('1000', '1100', '0100', '0110', '0010', '0011', '0001', '1001')


@pytest.mark.parametrize('env_type', [1, 2, 3, 4])
def test_learns_in_each_environment(system_factory, env_type):
    """Each LCS reaches 100% on its last fifty and its strongest rules are the right ones."""
    s = system_factory(env_type, BUDGET)
    assert s.run(BUDGET), f'only {len(s.records)} of {BUDGET} steps'
    program = s.trainer.program
    for name in LCS_NAMES:
        assert program.performance[name].last_block == 1.0, (name, program.summary())
    # The strongest rules (highest bid, no noise) answer right every message of the last block.
    late = s.records[-50:]
    for observation in {r['observation'] for r in late}:
        assert best_rule(s.lcs['lcs_c'].lcs.system, observation).action == observation[0]
    for name in ('lcs_1', 'lcs_2'):
        seen = {r['observation'][1:] for r in late if r['lcs'] == name}
        for direction in seen:
            rule = best_rule(s.lcs[name].lcs.system, direction)
            assert move_of(rule.action) == move_of(direction), (name, direction, rule)
    # ... and ros2 topic echo /performance shows the same numbers, labelled.
    last = parse_performance(s.performance[-1])
    assert last['step'] == BUDGET - 1
    for name in (*LCS_NAMES, 'system'):
        p = program.performance[name]
        assert last[name] == (round(p.cumulative, 3), p.last_block)


def test_same_records_as_the_pure_core(system_factory):
    """The distributed run is, step for step, the pure core's run with the same seed."""
    s = system_factory(4, 600, seed=5)
    assert s.run(600)
    assert s.records == core_records(4, 600, 5)


def test_repeated_and_stale_messages_change_nothing(system_factory, ros_context):
    """Every observation and reward arrives twice, plus stale ones: the run is unchanged."""
    s = system_factory(3, 400, seed=2)
    echo = rclpy.create_node('echo', context=ros_context)
    s.nodes.append(echo)
    s.executor.add_node(echo)
    pubs = {t: echo.create_publisher(String, t, STEP_QOS)
            for t in [OBSERVATION] + [f'{n}/reward' for n in LCS_NAMES]}

    seen = set()

    def repeat(topic):
        def callback(msg):
            if (topic, msg.data) not in seen:  # once: the echo hears its own messages too
                seen.add((topic, msg.data))
                pubs[topic].publish(msg)
                pubs[OBSERVATION].publish(String(data='step=0 bits=10000'))
        return callback
    for topic in pubs:
        echo.create_subscription(String, topic, repeat(topic), STEP_QOS)
    assert s.run(400)
    assert s.records == core_records(3, 400, 2)
    assert s.lcs['lcs_c'].dropped > 0  # the stale step-0 messages were recognised
