"""
The run's instruments in the nodes and the supervisor, each equal to the core's run.

The pure core's are in test_architecture.py. Here: the flat LCS node, the modular schedule, the
bucket brigade's payment as a message of its own, and the population samples in supervised runs.
"""

import csv
import json
import math
import os
import subprocess

from helpers import (BIN, core_rows, core_run, finish, leftovers, option_args, report_rows,
                     spin_until, state_bearing, supervisor, timeout)
import pytest
import rclpy
from rmlgs_ros import contract as c
from rmlgs_ros.conversions import (applied_to_ros, bits_from_ros, bits_to_ros, payment_from_ros,
                                   payment_to_ros, reward_to_ros, step_done_to_ros)
from rmlgs_ros.core.record import applied_fields
from rmlgs_ros.core.roles import MOVERS
from rmlgs_ros.nodes import factory
from rmlgs_ros.nodes.base import make_executor
from rmlgs_ros.report.figures import _run_title
from rmlgs_ros.report.reader import load_report
from std_msgs.msg import Float64MultiArray


def population_by_lcs(rows):
    """Return population rows (dicts) as lcs -> their rows as strings, in order of cycles."""
    out = {}
    for row in rows:
        out.setdefault(str(row['lcs']), []).append({k: str(v) for k, v in row.items()})
    return {lcs: sorted(rs, key=lambda r: int(r['cycle'])) for lcs, rs in out.items()}


def report_population(folder):
    """Return the report's population.csv by LCS."""
    with open(folder / 'population.csv', newline='') as f:
        return population_by_lcs(csv.DictReader(f))


def test_supervised_flat_run_is_the_core_run(tmp_path):
    """--architecture flat: 3 nodes as processes; the core's steps and populations; the report."""
    steps, seed = 400, 3
    proc, tag = supervisor(tmp_path, '--architecture', 'flat', '--env-type', '2', '--steps',
                           str(steps), '--seed', str(seed))
    out = finish(proc, tmp_path, 180)
    assert proc.returncode == 0, out
    assert 'all 3 nodes discovered' in out
    assert '\n  flat ' in out and '\n  system ' in out and '\n  lcs_c ' not in out
    folder, rows = report_rows(tmp_path)
    assert rows == core_rows(2, steps, seed, architecture='flat')
    records, experiment = core_run(2, steps, seed, architecture='flat')
    assert report_population(folder) == population_by_lcs(experiment.population)
    assert len(experiment.population) == steps // 100
    config = json.loads((folder / 'config.json').read_text())
    summary = json.loads((folder / 'summary.json').read_text())
    assert config['architecture'] == summary['architecture'] == 'flat'
    assert set(summary['performance']) == {'flat', 'system'}
    assert summary['performance']['flat'] == experiment.program.summary()['performance']['flat']
    assert {f.split('.')[0] for f in os.listdir(folder / 'rules')} == {'flat'}
    for name in ('fig6_cumulative.png', 'fig7_last50.png', 'population.png', 'rules.png'):
        assert (folder / 'figures' / name).is_file(), name
    assert _run_title(load_report(str(folder))).startswith('flat (one LCS), env type 2')
    assert leftovers(tag) == []


@pytest.mark.parametrize('mode, options', [
    (('--in-process',), ()), ((), ('--credit', 'bucket_brigade')),
    (('--in-process',), ('--schedule', 'modular', '--pretrain-steps', '150'))],
    ids=('paper', 'bucket_brigade', 'modular'))
def test_supervised_runs_are_the_core_runs(tmp_path, mode, options):
    """steps.csv and population.csv are the core's with the same options."""
    steps, seed = 400, 6
    proc, tag = supervisor(tmp_path, *mode, '--env-type', '3', '--steps', str(steps),
                           '--seed', str(seed), '--no-figures', *options)
    out = finish(proc, tmp_path, 180)
    assert proc.returncode == 0, out
    kwargs = {k.lstrip('-').replace('-', '_'): v for k, v in zip(options[::2], options[1::2])}
    kwargs = {k: int(v) if k == 'pretrain_steps' else v for k, v in kwargs.items()}
    folder, rows = report_rows(tmp_path)
    assert rows == core_rows(3, steps, seed, **kwargs)
    _, experiment = core_run(3, steps, seed, **kwargs)
    assert report_population(folder) == population_by_lcs(experiment.population)
    config = json.loads((folder / 'config.json').read_text())
    assert config['credit'] == kwargs.get('credit', 'immediate')
    assert config['pretrain_steps'] == kwargs.get('pretrain_steps', 0)
    assert 'warning' not in out  # the last population samples arrived too
    assert leftovers(tag) == []


def test_bucket_brigade_payment_is_a_message(system_factory):
    """LCS-1 or LCS-2 pays LCS-C on lcs_c/payment, once a step; the trainer pays LCS-C nothing."""
    steps = 300
    s = system_factory(1, steps, seed=2, credit='bucket_brigade')
    payments, rewards = {}, []
    c.subscribe(s.probe, c.PAYMENT,
                lambda m: payments.setdefault(*payment_from_ros(m)))
    c.subscribe(s.probe, c.lcs_topic('lcs_c', 'reward'), rewards.append)
    assert s.run(steps)
    assert sorted(payments) == list(range(steps))
    assert [payments[r['step']] for r in s.records] == [r['lcs_c_reward'] for r in s.records]
    assert rewards == []
    assert s.records == core_run(1, steps, 2, credit='bucket_brigade')[0]
    assert len({r['lcs_c_reward'] for r in s.records}) > 10  # bids, not the trainer's +3 / -20


def test_modular_schedule_freezes_the_nodes(system_factory):
    """LCS-C is silent for pretrain_steps steps; then LCS-1 and LCS-2 have learning off."""
    pretrain, steps = 200, 450
    s = system_factory(2, steps, seed=1, schedule='modular', pretrain_steps=pretrain)
    assert s.run(steps)
    assert all((r['lcs_c_action'] == '') == (r['step'] < pretrain) for r in s.records)
    for name in MOVERS:
        node = s.lcs[name]
        assert node.get_parameter('lcs.learning').value is False
        assert node.get_parameter('lcs.covering').value is False
        assert node.lcs.system.params.learning is False
    assert s.lcs['lcs_c'].get_parameter('lcs.learning').value is True
    assert s.lcs['lcs_c'].lcs.system.counters['cycles'] == steps - pretrain
    performance = s.trainer.program.summary()['performance']
    assert performance['lcs_c']['responses'] == steps - pretrain
    assert s.records == core_run(2, steps, 1, schedule='modular', pretrain_steps=pretrain)[0]


@pytest.mark.parametrize('args, text', [
    (('--architecture', 'flat', '--credit', 'bucket_brigade'), '--architecture: the flat'),
    (('--schedule', 'modular', '--credit', 'bucket_brigade'), '--schedule: schedule modular'),
    (('--schedule', 'modular', '--pretrain-steps', '0'), '--pretrain-steps'),
    (('--architecture', 'flat', '--nodes', 'world,lcs_c'), 'unknown node(s) lcs_c')])
def test_meaningless_options_are_refused(args, text):
    """A combination the core refuses: one line naming the option, exit 2, nothing started."""
    proc = subprocess.run([os.path.join(BIN, 'supervisor'), *args], capture_output=True,
                          text=True, timeout=timeout(30))
    assert proc.returncode == 2
    assert text in proc.stderr and 'Traceback' not in proc.stderr


def test_bad_and_stale_payments_change_nothing(system_factory, ros_context):
    """
    Malformed payments, too large ones and payments for other steps, every step: the core's run.

    (A well-formed payment for the pending step would be taken, like a forged reward: without
    authenticated publishers a node cannot tell it from the real one.)
    """
    steps = 250
    s = system_factory(4, steps, seed=8, credit='bucket_brigade')
    forger = rclpy.create_node('forger', context=ros_context)
    s.nodes.append(forger)
    s.executor.add_node(forger)
    pub = c.advertise(forger, c.PAYMENT)

    def forge(msg):
        step = bits_from_ros(msg, 5)[0]
        for bad in ([float(step)], [float(step), math.nan], [step + 0.5, 1.0],
                    [float(step), 1e9], [float(step), 1.0, 2.0]):
            pub.publish(Float64MultiArray(data=bad))
        # Not the next step: once its step_done is out, it is the pending step, and a payment
        # for it that arrives late is taken (as the real one would be).
        for other in (step + 2, step + 7, step - 1):
            if other >= 0:
                pub.publish(payment_to_ros(other, 123.0))
    c.subscribe(forger, c.OBSERVATION, forge)
    assert s.run(steps)
    assert s.records == core_run(4, steps, 8, credit='bucket_brigade')[0]
    assert s.lcs['lcs_c'].dropped > 0 and s.trainer.dropped > 0


@pytest.mark.parametrize('role, options, order', [
    ('flat', {}, ('next', 'done', 'reward')), ('flat', {}, ('reward', 'next', 'done')),
    ('flat', {}, ('done', 'next', 'reward')),
    ('lcs_c', {'credit': 'bucket_brigade'}, ('next', 'done', 'reward')),
    ('lcs_c', {'credit': 'bucket_brigade'}, ('done', 'next', 'reward'))])
def test_the_next_step_before_it_is_pending_is_taken_once_it_is(
        make_node, ros_context, role, options, order):
    """
    The world's step k+1 before step_done k or the reward (payment) k changes nothing.

    It is kept, and answered once step_done k (after the world's applied k) and the reward are
    in, with no resend.
    """
    node = make_node(factory.make_node, role, cli_args=['--ros-args', *option_args(options)])
    probe = make_node(rclpy.create_node, 'probe')
    executor = make_executor(ros_context)
    for n in (node, probe):
        executor.add_node(n)
    actions = []
    width = 5 if role == 'flat' else 1
    c.subscribe(probe, c.lcs_topic(role, 'action'),
                lambda m: actions.append(bits_from_ros(m, width)[0]))
    pubs = {'observation': c.advertise(probe, c.OBSERVATION),
            'state': c.advertise(probe, c.WORLD_STATE),
            'done': c.advertise(probe, c.STEP_DONE), 'applied': c.advertise(probe, c.APPLIED)}
    if role == 'flat':
        pubs['reward'], reward = c.advertise(probe, c.lcs_topic(role, 'reward')), reward_to_ros
    else:
        pubs['reward'], reward = c.advertise(probe, c.PAYMENT), payment_to_ros
    messages = {'next': ('observation', bits_to_ros(1, '00110')),
                'done': ('done', step_done_to_ros(0)), 'reward': ('reward', reward(0, 3.0))}
    assert spin_until(executor, lambda: all(p.get_subscription_count() for p in pubs.values()),
                      10)
    for step, bits in ((0, '01000'), (1, '00110')):
        pubs['state'].publish(state_bearing(step, bits))
    pubs['observation'].publish(bits_to_ros(0, '01000'))
    assert spin_until(executor, lambda: actions == [0], 10)
    pubs['applied'].publish(applied_to_ros(0, applied_fields((0, 1), 1, (2, 3), (4, 5))))
    for what in order:
        topic, msg = messages[what]
        pubs[topic].publish(msg)
        if what != order[-1]:
            spin_until(executor, lambda: False, 0.2)  # each one in, in this order
            assert 1 not in actions
    assert spin_until(executor, lambda: 1 in actions, 10), actions
    assert actions.count(1) == 1 and node.last_step == 1 and node.pending_step == 1
    executor.shutdown()
