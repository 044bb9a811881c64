"""Every parameter of every node: checked at start (exit 2, one line) and at run time (refused)."""

import json
import math
import os
import subprocess

from helpers import BIN, timeout
import pytest
from rclpy.parameter import Parameter
from rmlgs_ros.nodes import factory
from rmlgs_ros.nodes.trainer_node import TrainerNode
from rmlgs_ros.nodes.world_node import WorldNode


@pytest.mark.parametrize('exe, param, name', [
    ('lcs_1', 'condition_bits:=0', 'condition_bits'),
    ('lcs_c', 'condition_bits:=70', 'condition_bits'),
    ('lcs_2', 'action_bits:=-1', 'action_bits'),
    ('world', 'seed:=-1', 'seed'),
    ('lcs_1', 'seed:=-1', 'seed'),
    ('lcs_2', 'cells:=-2', 'cells'),
    ('lcs_1', 'max_abs_reward:=-1.0', 'max_abs_reward'),
    ('lcs_1', 'max_abs_reward:=.nan', 'max_abs_reward'),
    ('lcs_c', 'checkpoint.period:=-1', 'checkpoint.period'),
    ('world', 'world.robot_starts:=[1,2,3]', 'world.robot_starts'),
    ('world', 'recorders:=-3', 'recorders'),
    ('world', 'resend_timeout:=.inf', 'resend_timeout'),
    ('trainer', 'trainer.punishment:=.nan', 'trainer.punishment'),
    ('trainer', 'performance_period:=0', 'performance_period'),
    ('lcs_1', 'checkpoint.path:=/proc/none/lcs_1.json', 'checkpoint.path'),
    ('world', 'checkpoint.path:=/proc/none/world.jsonl', 'checkpoint.path'),
    ('lcs_1', 'rules_file:=/nonexistent/rules.json', 'rules_file')])
def test_a_bad_value_at_start_is_one_line_and_exit_2(exe, param, name):
    """Each bad value: one line naming the parameter, exit 2, no traceback."""
    proc = subprocess.run([os.path.join(BIN, exe), '--ros-args', '-p', param],
                          capture_output=True, text=True, timeout=timeout(60))
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and f'parameter {name}' in lines[0], lines
    assert 'Traceback' not in proc.stderr + proc.stdout


def refused(node, **values):
    """Set ``values`` as one batch; assert it is refused and no parameter changed; the reason."""
    names = [n.replace('__', '.') for n in values]
    before = {n: node.get_parameter(n).value for n in names}
    result = node.set_parameters_atomically(
        [Parameter(n, value=v) for n, v in zip(names, values.values())])
    assert not result.successful, values
    assert {n: node.get_parameter(n).value for n in names} == before
    return result.reason


@pytest.mark.parametrize('values, name', [
    ({'max_abs_reward': math.nan}, 'max_abs_reward'),
    ({'max_abs_reward': math.inf}, 'max_abs_reward'),
    ({'max_abs_reward': -1.0}, 'max_abs_reward'),
    ({'checkpoint__period': -1}, 'checkpoint.period'),
    ({'checkpoint__path': '/proc/none/lcs.json'}, 'checkpoint.path'),
    ({'lcs__p_mutation': math.nan}, 'lcs.p_mutation'),
    ({'rules_file': '/nonexistent.json'}, 'rules_file')])
def test_an_lcs_refuses_a_bad_value_at_run_time(make_node, values, name):
    """Refused with the reason; the node goes on with what it had."""
    node = make_node(factory.make_node, 'lcs_1')
    state = json.dumps(node.lcs.system.state())
    assert name in refused(node, **values)
    assert node.config[''].max_abs_reward == 1000.0 and node.config['checkpoint'].period == 0
    assert node.config['checkpoint'].path == '' and json.dumps(node.lcs.system.state()) == state


def test_a_refused_batch_is_not_applied_in_part(make_node, tmp_path):
    """A good rules file, a good limit and one bad value in one batch: none of it is applied."""
    node = make_node(factory.make_node, 'lcs_1')
    other = make_node(factory.make_node, 'lcs_1', cli_args=[
        '--ros-args', '-p', 'seed:=9', '-p', 'lcs.initial_size:=7'])
    other.save(str(tmp_path / 'rules.json'))
    state = json.dumps(node.lcs.system.state())
    params = node.lcs.system.params
    reason = refused(node, rules_file=str(tmp_path / 'rules.json'), max_abs_reward=50.0,
                     checkpoint__period=10, lcs__p_mutation=1.5)
    assert 'p_mutation' in reason
    assert json.dumps(node.lcs.system.state()) == state  # the rules file was not loaded
    assert node.lcs.system.params == params and node.config[''].max_abs_reward == 1000.0
    assert node.config['checkpoint'].period == 0
    result = node.set_parameters_atomically([  # the same batch without the bad value
        Parameter('rules_file', value=str(tmp_path / 'rules.json')),
        Parameter('max_abs_reward', value=50.0), Parameter('checkpoint.period', value=10),
        Parameter('lcs.p_mutation', value=0.05)])
    assert result.successful, result.reason
    assert node.lcs.system.size == 7 and node.config[''].max_abs_reward == 50.0
    assert node.config['checkpoint'].period == 10 and node.lcs.system.params.p_mutation == 0.05


def test_a_rules_file_brings_its_rules_not_its_steps(make_node, tmp_path):
    """Another run's store (saved at its step 500) is the rules only: this run's steps go on."""
    other = make_node(factory.make_node, 'lcs_2')
    other.last_step = other.rewarded_step = 500
    other.save(str(tmp_path / 'rules.json'))
    node = make_node(factory.make_node, 'lcs_2',
                     cli_args=['--ros-args', '-p', f'rules_file:={tmp_path / "rules.json"}'])
    assert node.last_step == -1 and node.rewarded_step == -1
    assert node.lcs.system.rules() == other.lcs.system.rules()


@pytest.mark.parametrize('values, name', [
    ({'trainer__reward': -3.0}, 'trainer.reward'),
    ({'trainer__punishment': 5.0}, 'trainer.punishment'),
    ({'trainer__reward': math.nan}, 'trainer.reward'),
    ({'trainer__punishment': -math.inf}, 'trainer.punishment'),
    ({'performance_period': 0}, 'performance_period'),
    ({'trainer__reward': 4.0, 'performance_period': -2}, 'performance_period'),
    ({'trainer__block': 10}, 'read-only'),
    ({'checkpoint__path': '/tmp/x.jsonl'}, 'read-only')])
def test_the_trainer_refuses_a_bad_value_at_run_time(make_node, values, name):
    """Refused with the reason; the program's reward, punishment and period are unchanged."""
    node = make_node(TrainerNode)
    assert name in refused(node, **values)
    assert node.program.config == node.parameters.config['trainer']
    assert (node.program.reward_for(True), node.program.reward_for(False)) == (3.0, -20.0)
    assert node.config[''].performance_period == 10


def test_the_trainer_applies_its_run_time_parameters(make_node):
    """A new reward, punishment and performance period are used from the next judgement."""
    node = make_node(TrainerNode)
    result = node.set_parameters_atomically([
        Parameter('trainer.reward', value=5.0), Parameter('trainer.punishment', value=-7.5),
        Parameter('performance_period', value=25)])
    assert result.successful, result.reason
    assert (node.program.reward_for(True), node.program.reward_for(False)) == (5.0, -7.5)
    assert node.config[''].performance_period == 25


@pytest.mark.parametrize('name, value', [('seed', 3), ('world.env_type', 2), ('steps', 10),
                                         ('resend_timeout', 1.0), ('world.goal', [3, 3])])
def test_the_world_parameters_are_read_only(make_node, name, value):
    """The world's parameters are fixed at start: a change is refused, saying so."""
    node = make_node(WorldNode)
    assert 'read-only' in refused(node, **{name.replace('.', '__'): value})


@pytest.mark.parametrize('args', [['-p', 'steps:=[1,'], ['--params-file', '/nonexistent.yaml']])
def test_ros_arguments_that_rcl_cannot_parse_are_one_line_and_exit_2(args):
    """The rcl library logs a line; the node adds one saying what it could not parse."""
    proc = subprocess.run([os.path.join(BIN, 'world'), '--ros-args', *args],
                          capture_output=True, text=True, timeout=timeout(60))
    ours = [line for line in proc.stderr.splitlines() if not line.startswith('[ERROR]')]
    assert proc.returncode == 2, proc.stderr
    assert len(ours) == 1 and args[1] in ours[0] and 'Traceback' not in proc.stderr, ours
