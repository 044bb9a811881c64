"""Torn and truncated checkpoints: a node goes on from its last whole entry, never from scratch."""

import json
import os
import subprocess

from helpers import BIN, core_records, observe, spin_until, System, timeout
import pytest
import rclpy
from rmlgs_ros import contract as c
from rmlgs_ros.conversions import bits_to_ros, reward_to_ros, step_done_to_ros
from rmlgs_ros.core.files import Journal, previous
from rmlgs_ros.core.reinforcement import ReinforcementProgram
from rmlgs_ros.core.roles import MOVERS, stream_seed
from rmlgs_ros.core.world import World, WorldConfig
from rmlgs_ros.nodes import factory
from rmlgs_ros.nodes.base import make_executor
from rmlgs_ros.nodes.parameters import ConfigError
from rmlgs_ros.nodes.trainer_node import TrainerNode
from rmlgs_ros.nodes.world_node import WorldNode


def resume_args(path):
    """Return the arguments of a node restarted from the checkpoint ``path``."""
    return ['--ros-args', '-p', f'checkpoint.path:={path}', '-p', 'checkpoint.resume:=true']


def drop(executor, node):
    """
    Take ``node`` out of a spinning ``executor`` and destroy it, as a process that died.

    Its timers are cancelled and the executor spins a little first: an event already queued for
    it (Kilted's EventsExecutor) would otherwise run on a destroyed node (``InvalidHandle``).
    """
    for timer in node.timers:
        timer.cancel()
    executor.remove_node(node)
    spin_until(executor, lambda: False, 0.2)
    node.destroy_node()


def world_journal(path, steps, rotate=1000):
    """Write the world journal of ``steps`` steps as the world node does; return the world."""
    world = World(WorldConfig(), stream_seed(0, 'world'))
    journal = Journal(path, rotate=rotate)
    for _ in range(steps):
        world.apply((1, 1), 1)
        journal.append(world.snapshot())
    journal.close()
    return world


def test_the_world_goes_on_from_its_last_whole_step(make_node, tmp_path):
    """A line torn by a kill is skipped: the world resumes at the step before it, same stream."""
    path = tmp_path / 'world.jsonl'
    world = world_journal(path, 40)
    with open(path, 'a') as f:
        f.write(json.dumps(world.snapshot())[:50])
    node = make_node(WorldNode, cli_args=resume_args(path))
    assert node.world.step == 40 and node.world.snapshot() == world.snapshot()


@pytest.mark.parametrize('grants, restored', [
    ({'0': 540}, {0: 540}), (None, {}), ({'0': -1}, {}), ({'5': 540}, {}), ([1], {})])
def test_a_restarted_world_keeps_the_grants_it_had(make_node, tmp_path, grants, restored):
    """
    The journal's grants come back: the world may run as far as its recorder had allowed.

    Without them a restarted world can wait 25 s and more for a grant, holding the run at the
    next step. An invalid entry (a reader that is not one, a negative step) gives none.
    """
    path = tmp_path / 'world.jsonl'
    world = world_journal(path, 40)
    journal = Journal(path)
    journal.append({**world.snapshot(), **({'grants': grants} if grants is not None else {})})
    journal.close()
    node = make_node(WorldNode, cli_args=[*resume_args(path), '-p', 'recorders:=1'])
    assert node.world.step == 40 and node._grants == restored
    node._granters = 1  # the supervisor's publisher on `recorded`
    assert node._held_back() == (not restored)


@pytest.mark.parametrize('damage', ['empty', 'torn', 'missing'])
def test_a_cut_world_journal_falls_back_to_the_previous_file(make_node, tmp_path, damage):
    """The journal cut to nothing after a rotation: the previous file's last step, not step 0."""
    path = tmp_path / 'world.jsonl'
    world_journal(path, 12, rotate=10)  # rotated at step 1 and 11: the previous ends at step 10
    if damage == 'missing':
        path.unlink()
    else:
        path.write_text('' if damage == 'empty' else '{"step": 12, "epis')
    node = make_node(WorldNode, cli_args=resume_args(path))
    assert node.world.step == 10


def test_a_world_journal_with_nothing_whole_refuses_to_start(make_node, tmp_path):
    """Neither file has a whole state: the world refuses to start at step 0 in a run's middle."""
    path = tmp_path / 'world.jsonl'
    path.write_text('{"step": 12, "epis')
    with open(previous(path), 'w') as f:
        f.write('garbage\n')
    with pytest.raises(ConfigError, match='checkpoint.path'):
        make_node(WorldNode, cli_args=resume_args(path))
    proc = subprocess.run([os.path.join(BIN, 'world'), *resume_args(path)],
                          capture_output=True, text=True, timeout=timeout(60))
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and 'checkpoint.path' in lines[0], lines


def trainer_journal(path, steps):
    """Write a trainer journal as the trainer node does; return its last program snapshot."""
    program = ReinforcementProgram()
    journal = Journal(path, keep=16, rotate=20)
    for step in range(steps):
        program.score(True, 'lcs_1', step % 3 == 0)
        journal.append({'recorded': step, 'record': json.dumps({'step': step}),
                        'program': program.snapshot()})
    journal.close()
    return program.snapshot()


@pytest.mark.parametrize('damage', ['torn', 'empty'])
def test_a_cut_trainer_journal_goes_on_from_its_last_whole_entry(make_node, tmp_path, damage):
    """Torn: the last whole line. Cut to nothing: the previous file. Never a fresh start."""
    path = tmp_path / 'trainer.jsonl'
    trainer_journal(path, 30)  # rotated every few steps (keeping 16): the previous ends earlier
    with open(path) as f:
        lines = f.readlines()
    with open(previous(path)) as f:
        before = json.loads(f.readlines()[-1])['recorded']
    assert 16 <= before < 29
    if damage == 'torn':
        path.write_text(''.join(lines[:-1]) + lines[-1][:40])
        expected = 28
    else:
        path.write_text('')
        expected = before
    node = make_node(TrainerNode, cli_args=resume_args(path))
    assert node.recorded == expected
    assert node.program.performance['lcs_c'].total == expected + 1
    assert [json.loads(r)['step'] for r in node.recent] == list(range(expected - 15,
                                                                      expected + 1))


def test_a_truncated_rule_store_goes_on_from_the_previous_one(make_node, tmp_path):
    """The rule-store checkpoint keeps the previous file: a torn one falls back to it."""
    path = tmp_path / 'lcs_1.json'
    node = make_node(factory.make_node, 'lcs_1',
                     cli_args=['--ros-args', '-p', f'checkpoint.path:={path}'])
    node.last_step = node.rewarded_step = 100
    node.save()
    rules = node.lcs.system.rules()
    node.lcs.system.add_rule('1111', '0001', 99.0)
    node.last_step = node.rewarded_step = 150
    node.save()
    path.write_text(path.read_text()[:200])  # cut short
    restarted = make_node(factory.make_node, 'lcs_1', cli_args=resume_args(path))
    assert restarted.last_step == 100 and restarted.lcs.system.rules() == rules


def test_the_periodic_checkpoint_is_binary_and_resumes_exactly(make_node, tmp_path):
    """
    Every ``checkpoint.period`` cycles the store is saved as arrays (its cost a copy of them).

    A restarted node has the store exactly as saved; a torn one falls back to the previous
    checkpoint; at shutdown the store is saved as JSON, readable.
    """
    path = tmp_path / 'lcs_c.json'
    args = ['--ros-args', '-p', f'checkpoint.path:={path}', '-p', 'checkpoint.period:=1']
    node = make_node(factory.make_node, 'lcs_c', cli_args=args)
    states = []
    for step in range(2):
        observe(node, step, '01000')
        node.on_reward(reward_to_ros(step, 3.0))  # rewarded: the checkpoint of the step
        node.on_step_done(step_done_to_ros(step))  # the next step is pending once it comes
        assert path.read_bytes()[:4] == b'PK\x03\x04'
        states.append(node.lcs.system.state())
    restarted = make_node(factory.make_node, 'lcs_c', cli_args=resume_args(path))
    assert restarted.last_step == 1 and restarted.lcs.system.state() == states[1]
    path.write_bytes(path.read_bytes()[:-100])  # cut short
    restarted = make_node(factory.make_node, 'lcs_c', cli_args=resume_args(path))
    assert restarted.last_step == 0 and restarted.lcs.system.state() == states[0]
    node.close()
    assert json.loads(path.read_text())['rules'] == states[1]['rules']


def test_a_store_nested_too_deeply_is_one_line_and_changes_nothing(make_node, tmp_path):
    """
    ``'[' * 200000``: as rules_file, a refusal naming the file; as a checkpoint, the previous one.

    At start the node stops with one line (exit 2); at run time the parameter is refused and the
    store stays; a checkpoint so damaged falls back to its previous file.
    """
    deep = tmp_path / 'deep.json'
    deep.write_text('[' * 200000)
    with pytest.raises(ConfigError, match=f'rules_file: {deep}: cannot read a rule store'):
        make_node(factory.make_node, 'lcs_1', cli_args=['--ros-args', '-p', f'rules_file:={deep}'])
    proc = subprocess.run([os.path.join(BIN, 'lcs_1'), '--ros-args', '-p', f'rules_file:={deep}'],
                          capture_output=True, text=True, timeout=timeout(60))
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and str(deep) in lines[0], lines
    node = make_node(factory.make_node, 'lcs_1')
    state = node.lcs.system.state()
    result = node.set_parameters([rclpy.parameter.Parameter('rules_file', value=str(deep))])[0]
    assert not result.successful and str(deep) in result.reason
    assert node.lcs.system.state() == state
    path = tmp_path / 'lcs_1.json'
    node.lcs.system.add_rule('1111', '0001', 99.0)
    node.last_step = node.rewarded_step = 100
    node.save(str(path))
    os.replace(path, previous(path))
    path.write_text('[' * 200000)
    restarted = make_node(factory.make_node, 'lcs_1', cli_args=resume_args(path))
    assert restarted.last_step == 100 and restarted.lcs.system.rules() == node.lcs.system.rules()


@pytest.mark.parametrize('name, message', [('lcs_c', '01000'), ('lcs_1', '1000')])
def test_a_restarted_lcs_answers_its_last_step_again(ros_context, make_node, tmp_path, name,
                                                     message):
    """
    Killed after its checkpoint of step 0: asked step 0 again, it answers as it did then.

    The checkpoint holds the last step's answer, so a restarted LCS-C forwards the message
    again: with nothing to re-send, LCS-1/2 would never get the step, and the run would stall
    with "no move" until the stall timeout (as a pair of kills can make it).
    """
    path = tmp_path / f'{name}.json'
    args = ['--ros-args', '-p', f'checkpoint.path:={path}', '-p', 'checkpoint.period:=1']
    first = make_node(factory.make_node, name, cli_args=args)
    probe = make_node(rclpy.node.Node, 'probe')
    got = []
    topics = [c.lcs_topic(m, 'input') for m in MOVERS] if name == 'lcs_c' \
        else [c.lcs_topic(name, 'cmd_move')]
    for topic in topics:
        c.subscribe(probe, topic, lambda msg, topic=topic: got.append((topic, msg)))
    executor = make_executor(ros_context)
    for node in (first, probe):
        executor.add_node(node)
    if name == 'lcs_c':
        observe(first, 0, message)
    else:
        first.on_observation(bits_to_ros(0, '0' + message))  # the world's observation
        first.on_input(bits_to_ros(0, message))
    first.on_reward(reward_to_ros(0, 3.0))  # rewarded: the checkpoint of step 0 is written
    assert spin_until(executor, lambda: len(got) == 1, 10)
    drop(executor, first)  # as a SIGKILL: no checkpoint at shutdown
    again = make_node(factory.make_node, name,
                      cli_args=resume_args(path) + ['-p', 'checkpoint.period:=1'])
    executor.add_node(again)
    assert again.last_step == 0
    again.on_input(bits_to_ros(0, message))  # the world sends step 0 again
    assert spin_until(executor, lambda: len(got) == 2, 10)
    assert got[1][0] == got[0][0] and got[1][1] == got[0][1]
    assert again.lcs.system.counters['cycles'] == 1  # answered again, nothing learnt


class Killed(Exception):
    """The world process died (here: while it wrote its journal)."""


@pytest.mark.parametrize('damage', ['torn', 'rotated'])
def test_a_world_killed_while_writing_its_journal_resumes_and_the_run_completes(
        ros_context, tmp_path, damage):
    """
    The five nodes in one process; the world dies while it journals step 150.

    Torn: half its line is written. Rotated: the journal was being rewritten, and the new file
    is empty (the previous one holds the steps before). A new world resumes from the last whole
    entry and the run goes on: every step once, in order, the pure core's run.
    """
    steps, path = 400, tmp_path / 'world.jsonl'
    s = System(ros_context, 1, steps, 3, args=['-p', f'world:checkpoint.path:={path}',
                                               '-p', 'world:checkpoint.resume:=true'])
    journal, append = s.world.journal, s.world.journal.append

    def dying_append(snapshot):
        if snapshot['step'] == 151:  # the world after applying step 150
            journal._file.write(json.dumps(snapshot)[:40])
            journal._file.flush()
            raise Killed
        append(snapshot)
    journal.append = dying_append
    try:
        with pytest.raises(Killed):
            spin_until(s.executor, lambda: False, 60)
        s.world.close()
        drop(s.executor, s.world)
        s.nodes.remove(s.world)
        if damage == 'rotated':
            whole = path.read_text().rsplit('\n', 1)[0] + '\n'
            with open(previous(path), 'w') as f:
                f.write(whole)
            path.write_text('')
        s.world = WorldNode(**s.kw)
        assert s.world.world.step == 150
        s.nodes.append(s.world)
        s.executor.add_node(s.world)
        assert s.run(steps, timeout=120), f'{len(s.records)} of {steps} steps'
        assert [r['step'] for r in s.records] == list(range(steps))
        assert s.records == core_records(1, steps, 3)
    finally:
        s.close()
