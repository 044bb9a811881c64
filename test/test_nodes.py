"""Integration tests: the five nodes spun in one process, on a private context and domain."""

from conftest import best_rule, core_records
import pytest
import rclpy
from rmlgs_ros import contract as c
from rmlgs_ros.contract import LCS_NAMES, OBSERVATION
from rmlgs_ros.conversions import bits_to_ros
from rmlgs_ros.core.world import move_of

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
    # ... and performance_data carries the same numbers, labelled (the line is for people).
    last = s.performance[-1]
    assert last['step'] == BUDGET - 1
    for name in (*LCS_NAMES, 'system'):
        p = program.performance[name]
        assert last[name] == (p.cumulative, p.last_block)
        assert f'{name}: all={p.cumulative:.3f} last50=1.000' in s.lines[-1]
    assert (last['episodes'], last['caught']) == (program.episodes, program.caught)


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
    topics = [OBSERVATION] + [c.lcs_topic(n, 'reward') for n in LCS_NAMES]
    pubs = {t: c.advertise(echo, t) for t in topics}

    seen = set()

    def repeat(topic):
        def callback(msg):
            key = (topic, tuple(msg.data))
            if key not in seen:  # once: the echo hears its own messages too
                seen.add(key)
                pubs[topic].publish(msg)
                pubs[OBSERVATION].publish(bits_to_ros(0, '10000'))
        return callback
    for topic in topics:
        c.subscribe(echo, topic, repeat(topic))
    assert s.run(400)
    assert s.records == core_records(3, 400, 2)
    assert s.lcs['lcs_c'].dropped > 0  # the stale step-0 messages were recognised
