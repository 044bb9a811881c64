"""Integration tests: the five nodes spun in one process, on a private context and domain."""

from helpers import best_rule, core_records, core_run, observe, spin_until
import pytest
import rclpy
from rmlgs_ros import contract as c
from rmlgs_ros.contract import OBSERVATION
from rmlgs_ros.conversions import bits_to_ros
from rmlgs_ros.core.reinforcement import MEASURES
from rmlgs_ros.core.roles import LCS_NAMES, MOVERS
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
    for name in MOVERS:
        seen = {r['observation'][1:] for r in late if r['lcs'] == name}
        for direction in seen:
            rule = best_rule(s.lcs[name].lcs.system, direction)
            assert move_of(rule.action) == move_of(direction), (name, direction, rule)
    # ... and performance_data carries the same numbers, labelled (the line is for people).
    last = s.performance[-1]
    assert last['step'] == BUDGET - 1
    for name in MEASURES:
        p = program.performance[name]
        assert last[name] == (p.cumulative, p.last_block)
        assert f'{name}: all={p.cumulative:.3f} last50=1.000' in s.lines[-1]
    assert (last['episodes'], last['caught']) == (program.episodes, program.caught)


@pytest.mark.parametrize('options', [
    {}, {'architecture': 'flat'}, {'credit': 'bucket_brigade'},
    {'schedule': 'modular', 'pretrain_steps': 250}],
    ids=lambda o: '-'.join(map(str, o.values())) or 'paper')
def test_same_records_as_the_pure_core(system_factory, options):
    """
    The distributed run is, step for step, the pure core's run with the same seed and options.

    The paper's hierarchy, the flat LCS, the bucket brigade and the modular schedule: the same
    records, and each LCS's population samples (every 100 of its cycles) the core's.
    """
    s = system_factory(4, 600, seed=5, **options)
    assert s.run(600)
    records, experiment = core_run(4, 600, 5, **options)
    assert s.records == records
    expected = {n: [r for r in experiment.population if r['lcs'] == n] for n in experiment.lcs}
    assert spin_until(s.executor, lambda: all(len(s.populations[n]) >= len(rows)
                                              for n, rows in expected.items()), 10)
    assert s.populations == expected
    assert sum(map(len, expected.values())) >= 6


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


def test_figures_every_period_and_after_the_last_step(system_factory):
    """performance_data comes every performance_period steps, and once more after the last."""
    s = system_factory(1, 23, seed=1)
    assert s.run(23)
    period = s.trainer.config[''].performance_period
    assert [p['step'] for p in s.performance] == [9, 19, 22] and period == 10
    program = s.trainer.program
    assert s.performance[-1]['lcs_c'] == (program.performance['lcs_c'].cumulative,
                                          program.performance['lcs_c'].last_block)
    assert spin_until(s.executor, lambda: s.lines[-1].startswith('step=22 |'), 10)


def test_a_late_subscriber_still_gets_the_last_figures(system_factory, ros_context):
    """A subscription to performance_data made after the last step still gets the last line."""
    s = system_factory(1, 23, seed=1)
    assert s.run(23)
    late = rclpy.create_node('late', context=ros_context)
    got = []
    c.subscribe(late, c.PERFORMANCE_DATA, got.append)
    s.executor.add_node(late)
    try:
        assert spin_until(s.executor, lambda: got and got[-1].data[0] == 22, 10), got
    finally:
        s.executor.remove_node(late)
        late.destroy_node()


def applied(step):
    """Return the world's applied message of ``step`` (a move north, the robot and the light)."""
    from rmlgs_ros.conversions import applied_to_ros
    from rmlgs_ros.core.record import applied_fields
    return applied_to_ros(step, applied_fields((0, 1), 1, (2, 3), (4, 5)))


def test_lcs_c_takes_a_step_only_once_it_is_pending(ros_context):
    """
    A step_done or an observation of the next step changes nothing until that step is pending.

    A step_done is taken once the world applied its step (its applied, or its observation of
    the step after). The next step's observation is kept until LCS-C was rewarded and that
    step_done is in, then taken at once; an observation no world state bears out never is.
    """
    from rmlgs_ros.conversions import reward_to_ros, step_done_to_ros
    from rmlgs_ros.nodes.factory import make_node
    node = make_node('lcs_c', context=ros_context)
    try:
        node.on_input(bits_to_ros(0, '01100'))  # no world state bears it out yet: kept
        assert node.last_step == -1
        observe(node, 0, '01100')
        node.on_reward(reward_to_ros(0, 3.0))
        node.on_step_done(step_done_to_ros(0))  # nothing says the world applied step 0: held
        assert node.recorded.last == -1 and node.last_step == 0
        observe(node, 1, '00011')  # the world's step 1: step 0 was applied
        assert node.recorded.last == 0 and node.last_step == 1 and node.dropped == 0
        node.on_input(bits_to_ros(2, '10100'))  # a forgery of step 2, first
        observe(node, 2, '00011')  # step 1 is not rewarded: kept
        node.on_reward(reward_to_ros(1, 3.0))
        assert node.last_step == 1 and node.dropped == 0  # step_done(1) is not in
        node.on_applied(applied(1))
        node.on_step_done(step_done_to_ros(2))  # a step the world has not applied: held
        node.on_step_done(step_done_to_ros(1))
        assert node.recorded.last == 1 and node.last_step == 2 and node.pending_step == 2
        assert node._answer[0] == '00011'  # the world's, not the forgery
        node.on_reward(reward_to_ros(2, 3.0))
        node.on_applied(applied(2))
        node.on_step_done(step_done_to_ros(2))  # step 3 is pending
        node.on_input(bits_to_ros(3, '10100'))  # a forgery of the pending step, first
        assert node.last_step == 2
        observe(node, 3, '00110')
        assert node.last_step == 3 and node._answer[0] == '00110' and node.dropped == 3
    finally:
        node.destroy_node()


@pytest.mark.parametrize('reward', ['comes', 'lost'])
def test_lcs_c_asks_again_for_a_reward_lost_before_the_trainer_matched_it(ros_context, reward):
    """
    The trainer recorded step 0 (step_done) and the world sent step 1; LCS-C has no reward.

    A reward published before the trainer's writer matched LCS-C is lost (it happens on Kilted).
    The world's next step makes LCS-C send its action again, which the trainer answers with the
    reward; without one, after GIVE_UP asks it goes on.
    """
    from rmlgs_ros.conversions import reward_to_ros, step_done_to_ros
    from rmlgs_ros.nodes.factory import make_node
    from rmlgs_ros.nodes.lcs_node import GIVE_UP
    node = make_node('lcs_c', context=ros_context)
    sent = []
    node.action_pub.publish = sent.append
    try:
        observe(node, 0, '01100')
        node.on_applied(applied(0))
        node.on_step_done(step_done_to_ros(0))
        assert node.recorded.last == -1 and len(sent) == 1  # held until the reward comes
        node.on_input(bits_to_ros(1, '00011'))
        assert len(sent) == 2 and node.dropped == 0  # its action again: the trainer answers it
        if reward == 'comes':
            node.on_reward(reward_to_ros(0, 3.0))
            assert node.lcs.system.counters['rewards'] == 1
        else:
            for _ in range(GIVE_UP - 1):
                node.on_input(bits_to_ros(1, '00011'))
            assert node.lcs.system.counters['rewards'] == 0
        assert node.recorded.last == 0 and node.pending_step is None
        observe(node, 1, '00011')
        assert node.last_step == 1 and node.pending_step == 1 and node.dropped == 0
    finally:
        node.destroy_node()
