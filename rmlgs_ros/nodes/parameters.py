"""A node's parameters on the graph: declared from the typed config, each batch checked whole."""

from __future__ import annotations

import sys
from typing import Callable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import InvalidParameterValueException, ParameterException
from rclpy.node import Node
from rmlgs_ros.nodes.config import build, Declared, declared, groups

INT64 = (-2 ** 63, 2 ** 63 - 1)  # an integer's side without a bound: the type's limit
DOUBLE = (-sys.float_info.max, sys.float_info.max)  # a float's: the largest finite double


class ConfigError(Exception):
    """A parameter is invalid at start: reported in one line, and the node exits non-zero."""


def descriptor(d: Declared, ranged: bool = True) -> ParameterDescriptor:
    """
    Return the descriptor of a declared parameter: its description, mutability and range.

    ROS ranges are closed: an open end (``(0, 1]``) is declared closed (the additional
    constraints say it), and the node's own check refuses the end itself.
    """
    out = ParameterDescriptor(description=d.doc, read_only=d.read_only)
    if ranged and d.bounds is not None:
        out.additional_constraints = f'in {d.bounds}'
        number, (low, high) = (float, DOUBLE) if isinstance(d.default, float) else (int, INT64)
        lo = low if d.bounds.lo is None else number(d.bounds.lo)
        hi = high if d.bounds.hi is None else number(d.bounds.hi)
        if number is float:
            out.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
        else:
            out.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=0)]
    return out


def _declare(node: Node, d: Declared):
    """Declare a parameter; one given out of its range is declared without it: build says."""
    try:
        return node.declare_parameter(d.name, d.default, descriptor(d))
    except InvalidParameterValueException:  # rcl's reason names no range: the check's does
        return node.declare_parameter(d.name, d.default, descriptor(d, ranged=False))


class Parameters:
    """
    The parameters of ``node`` as the node kind ``kind`` (``config.groups``) declares them.

    ``config[prefix]`` is each group's current dataclass. ``check(params)`` builds every group
    with a batch of changes applied, so the whole batch is validated before any of it is used.
    """

    def __init__(self, node: Node, kind: str):
        try:
            values = [_declare(node, d) for d in declared(kind)]
            self.config = build(groups(kind), {p.name: p.value for p in values})
        except (ValueError, TypeError, ParameterException) as e:
            raise ConfigError(f'{node.get_name()}: {e}') from None

    def check(self, params) -> dict:
        """Return every group with the batch ``params`` applied; ``ValueError`` if any is bad."""
        return build(self.config.items(), {p.name: p.value for p in params})

    def commit(self, config: dict) -> None:
        """Make ``config`` (from ``check``) the current values."""
        self.config = config


def on_set(parameters: Parameters, prepare: Callable[[dict, set], object],
           apply: Callable[[dict, set, object], None]):
    """
    Return an on-set-parameters callback: validate the whole batch, then apply all of it.

    ``prepare(config, names)`` does the node's own checks (raising ``ValueError``) and returns
    what ``apply(config, names, prepared)`` needs; nothing is applied unless all of it passed.
    """
    def callback(params) -> SetParametersResult:
        names = {p.name for p in params}
        try:
            config = parameters.check(params)
            prepared = prepare(config, names)
        except ValueError as e:
            return SetParametersResult(successful=False, reason=str(e))
        parameters.commit(config)
        apply(config, names, prepared)
        return SetParametersResult(successful=True)
    return callback
