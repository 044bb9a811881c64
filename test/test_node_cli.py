"""The node executables by hand: --help, an unknown argument, and the parameters' ranges."""

import os
import subprocess

from helpers import BIN, timeout
import pytest
from rclpy.parameter import Parameter
from rmlgs_ros.core.errors import Range
from rmlgs_ros.nodes import factory
from rmlgs_ros.nodes.config import declared
from rmlgs_ros.nodes.parameters import DOUBLE, INT64

EXECUTABLES = ('world', 'trainer', 'lcs_c', 'lcs_1', 'lcs_2', 'flat')


@pytest.mark.parametrize('exe', EXECUTABLES)
def test_help_prints_the_usage_and_every_parameter_without_starting_a_node(exe):
    """--help: the usage, then each parameter with its type, default and range; exit 0."""
    proc = subprocess.run([os.path.join(BIN, exe), '--help'], capture_output=True, text=True,
                          timeout=timeout(30))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f'usage: {exe} ') and proc.stderr == ''
    lines = {line.split()[0]: line for line in proc.stdout.splitlines() if line.startswith('  ')}
    assert set(lines) == {d.name for d in declared(exe)}
    for d in declared(exe):
        assert len(lines[d.name]) > len(d.doc) and lines[d.name].endswith(d.doc)
        assert (f'range {d.bounds}' in lines[d.name]) == (d.bounds is not None), lines[d.name]


@pytest.mark.parametrize('exe', EXECUTABLES)
def test_an_unknown_argument_is_refused_in_one_line(exe):
    """An argument outside --ros-args that the executable does not know: one line, exit 2."""
    proc = subprocess.run([os.path.join(BIN, exe), '--bogus', '--ros-args', '-p', 'seed:=1'],
                          capture_output=True, text=True, timeout=timeout(30))
    assert proc.returncode == 2 and proc.stdout == ''
    assert proc.stderr.count('\n') == 1 and '--bogus' in proc.stderr, proc.stderr


def test_the_ranges_are_the_checks():
    """A range in the field metadata is what the check refuses: each end, open or closed."""
    ranges = {d.name: d.bounds for d in declared('lcs_1')}
    assert ranges['lcs.c_bid'] == Range(0, 1, open_lo=True)
    assert str(ranges['lcs.c_bid']) == '(0, 1]'
    assert ranges['lcs.ga_period'] == Range(0) and str(ranges['lcs.ga_period']) == '[0, inf)'
    assert ranges['rules_file'] is None and ranges['lcs.learning'] is None
    assert {d.name: d.bounds for d in declared('trainer')}['trainer.punishment'] == \
        Range(None, 0, open_hi=True)


@pytest.mark.parametrize('kind', ('world', 'trainer', 'lcs_c', 'lcs_1', 'flat'))
def test_every_numeric_parameter_carries_its_range(make_node, kind):
    """ros2 param describe shows each number's range (an unbounded side: the type's limit)."""
    node = make_node(factory.make_node, kind)
    numbers = [d for d in declared(kind) if d.bounds is not None]
    assert numbers
    for d, descriptor in zip(numbers, node.describe_parameters([d.name for d in numbers])):
        limits = DOUBLE if isinstance(d.default, float) else INT64
        got = (descriptor.floating_point_range if isinstance(d.default, float)
               else descriptor.integer_range)
        assert len(got) == 1, d.name
        lo, hi = (limits[0] if d.bounds.lo is None else d.bounds.lo,
                  limits[1] if d.bounds.hi is None else d.bounds.hi)
        assert (got[0].from_value, got[0].to_value, got[0].step) == (lo, hi, 0), d.name
        assert descriptor.additional_constraints == f'in {d.bounds}'


@pytest.mark.parametrize('name, value, says', [
    ('lcs.c_bid', -3.0, 'Max: 1.0'),          # outside the closed hull: rcl's own refusal
    ('lcs.c_bid', 0.0, 'out of range (0, 1]'),  # the open end: the node's check
    ('lcs.ga_period', -1, 'Min: 0'),
    ('max_abs_reward', 0.0, 'out of range (0, inf)')])
def test_an_out_of_range_value_is_refused_stating_the_range(make_node, name, value, says):
    """A refusal at run time states the range."""
    node = make_node(factory.make_node, 'lcs_1')
    before = node.get_parameter(name).value
    result = node.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful and says in result.reason, result.reason
    assert node.get_parameter(name).value == before


def test_an_out_of_range_value_at_start_is_refused_stating_the_range():
    """At start too: one line naming the parameter and its range, exit 2."""
    proc = subprocess.run([os.path.join(BIN, 'lcs_1'), '--ros-args', '-p', 'lcs.c_bid:=-3.0'],
                          capture_output=True, text=True, timeout=timeout(30))
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        'error: lcs_1: parameter lcs.c_bid: value -3.0 is out of range (0, 1]']
