"""A node's parameters on the graph: declared from the typed config, each batch checked whole."""

from __future__ import annotations

import dataclasses
from typing import Callable

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rmlgs_ros.nodes.config import build, name_of, to_ros


class ConfigError(Exception):
    """A parameter is invalid at start: reported in one line, and the node exits non-zero."""


class Parameters:
    """
    A node's parameters, declared from their dataclass groups (``rmlgs_ros.nodes.config``).

    ``config[prefix]`` is each group's current dataclass. ``check(params)`` builds every group
    with a batch of changes applied, so the whole batch is validated before any of it is used.
    """

    def __init__(self, node: Node, node_groups):
        self.groups = list(node_groups)
        declared = []
        for prefix, defaults in self.groups:
            for f in dataclasses.fields(defaults):
                descriptor = ParameterDescriptor(
                    description=f.metadata.get('doc', ''),
                    read_only=f.metadata.get('read_only', False))
                declared.append((name_of(prefix, f.name), to_ros(getattr(defaults, f.name)),
                                 descriptor))
        try:
            values = node.declare_parameters('', declared)
            self.config = build(self.groups, {p.name: p.value for p in values})
        except (ValueError, TypeError, ParameterException) as e:
            raise ConfigError(f'{node.get_name()}: {e}') from None
        self.groups = [(prefix, self.config[prefix]) for prefix, _ in self.groups]

    def check(self, params) -> dict:
        """Return every group with the batch ``params`` applied; ``ValueError`` if any is bad."""
        try:
            return build(self.groups, {p.name: p.value for p in params})
        except TypeError as e:
            raise ValueError(str(e)) from None

    def commit(self, config: dict) -> None:
        """Make ``config`` (from ``check``) the current values."""
        self.config = config
        self.groups = [(prefix, config[prefix]) for prefix, _ in self.groups]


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
