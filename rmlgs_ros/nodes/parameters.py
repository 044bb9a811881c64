"""A node's parameters on the graph: declared from the typed config, each batch checked whole."""

from __future__ import annotations

from typing import Callable

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rmlgs_ros.nodes.config import build, declared, groups


class ConfigError(Exception):
    """A parameter is invalid at start: reported in one line, and the node exits non-zero."""


class Parameters:
    """
    The parameters of ``node`` as the node kind ``kind`` (``config.groups``) declares them.

    ``config[prefix]`` is each group's current dataclass. ``check(params)`` builds every group
    with a batch of changes applied, so the whole batch is validated before any of it is used.
    """

    def __init__(self, node: Node, kind: str):
        try:
            values = node.declare_parameters('', [
                (d.name, d.default, ParameterDescriptor(description=d.doc, read_only=d.read_only))
                for d in declared(kind)])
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
