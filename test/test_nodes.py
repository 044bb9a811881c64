"""Integration tests: the five nodes spun in one process, on a private context and domain."""

import json

from conftest import best_rule, spin_until
import pytest

rclpy = pytest.importorskip('rclpy')

from rmlgs_ros import contract as c  # noqa: E402
from rmlgs_ros.contract import LCS_NAMES, OBSERVATION  # noqa: E402
from rmlgs_ros.conversions import bits_to_ros, performance_from_ros  # noqa: E402
from rmlgs_ros.core.hierarchy import Experiment  # noqa: E402
from rmlgs_ros.core.record import check_record  # noqa: E402
from rmlgs_ros.core.world import move_of, WorldConfig  # noqa: E402
from rmlgs_ros.nodes.common import make_executor  # noqa: E402
from rmlgs_ros.nodes.lcs_node import LcsNode  # noqa: E402
from rmlgs_ros.nodes.trainer_node import TrainerNode  # noqa: E402
from rmlgs_ros.nodes.world_node import WorldNode  # noqa: E402

BUDGET = 3000  # steps after which every LCS is at 100% on its last-fifty block (seed 0)
SEED = 0
DIRECTIONS = ('1000', '1100', '0100', '0110', '0010', '0011', '0001', '1001')


class System:
    """The five nodes and a probe on one executor."""

    def __init__(self, context, env_type, steps, seed):
        args = ['--ros-args', '-p', f'seed:={seed}', '-p', f'steps:={steps}',
                '-p', f'world.env_type:={env_type}', '-p', 'recorders:=1']
        kw = {'context': context, 'cli_args': args, 'use_global_arguments': False}
        self.world = WorldNode(**kw)
        self.trainer = TrainerNode(**kw)
        self.lcs = {name: LcsNode(name, **kw) for name in LCS_NAMES}
        self.probe = rclpy.create_node('probe', context=context)
        self.records, self.performance, self.lines = [], [], []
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
            record = check_record(json.loads(msg.data))
        except ValueError:
            return
        if record['step'] == len(self.records):
            self.records.append(record)

    def run(self, steps, timeout=60.0):
        """Spin until ``steps`` records and the last performance message arrived."""
        def done():
            return len(self.records) >= steps and self.performance \
                and self.performance[-1]['step'] >= steps - 1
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

    def make(env_type, steps, seed=SEED):
        made.append(System(ros_context, env_type, steps, seed))
        return made[-1]
    yield make
    for system in made:
        system.close()


def core_records(env_type, steps, seed):
    """Return the records of the same run in the pure core, without ROS."""
    experiment = Experiment(WorldConfig(env_type=env_type), seed=seed)
    records = [experiment.step() for _ in range(steps)]
    for record in records:
        record.pop('outcome', None)
    return records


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
