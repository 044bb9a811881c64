"""What every RMLGS node shares: the executor, parameter helpers, the base node, its loop."""

from __future__ import annotations

import dataclasses
import re
import sys
from typing import Callable, Optional

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rmlgs_ros.nodes.params import build, name_of, to_ros

try:  # Jazzy (7.1.4+) and Kilted; Humble has none
    from rclpy.experimental import EventsExecutor
except ImportError:  # pragma: no cover - depends on the distribution
    EventsExecutor = None

SPIN_TIMEOUT = 0.1  # seconds; nothing spins without a timeout (rclpy 9.1.2's EventsExecutor)
WARN_PERIOD = 5.0  # seconds between repeats of a warning about bad input


def make_executor(context=None):
    """Return the fastest executor there is: EventsExecutor, else SingleThreadedExecutor."""
    cls = EventsExecutor or SingleThreadedExecutor
    return cls(context=context)


class Parameters:
    """
    A node's parameters, declared from their dataclass groups (``rmlgs_ros.nodes.params``).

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


class RecordedSteps:
    """
    The last step the trainer recorded, as a node of the step loop knows it (from step_done).

    It moves one step at a time: a step_done for the step after the last one moves it, one for
    an older step is a repeat (a resend, or the backlog a late subscriber gets), and one for any
    later step is refused, so no message for a step far ahead can move it.
    """

    def __init__(self, last: int = -1, adopt: bool = False):
        self.last = last
        self._adopt = adopt  # the first one heard may be any later step: where the run is

    def note(self, step: int) -> Optional[bool]:
        """Take a recorded step: True if it moved, None for a repeat, False if refused."""
        adopt, self._adopt = self._adopt, False
        if step == self.last + 1 or (adopt and step > self.last):
            self.last = step
            return True
        return None if step <= self.last else False


class RmlgsNode(Node):
    """A node of the step loop: counts and warns (rate-limited) about what it drops."""

    def __init__(self, default_name: str, **kwargs):
        super().__init__(kwargs.pop('node_name', default_name), **kwargs)
        self.dropped = 0

    def _drop(self, why: str) -> None:
        self.dropped += 1
        self.get_logger().warning(why, throttle_duration_sec=WARN_PERIOD)

    def close(self) -> None:
        """Finish before the node is destroyed (nothing to do by default)."""


class ConfigError(Exception):
    """A parameter is invalid at start: reported in one line, and the node exits non-zero."""


def run(make_node: Callable[[], Node], args=None) -> int:
    """Run one node until Ctrl-C or shutdown; report a bad parameter in one line (exit 2)."""
    try:
        rclpy.init(args=args)
    except _rclpy.RCLError as e:  # --ros-args that rcl cannot parse (a bad -p or params file)
        reason = re.sub(r', at \S+:\d+', '', str(e))
        print(f'error: invalid ROS arguments: {reason}', file=sys.stderr)
        return 2
    node = None
    code = 0
    try:
        node = make_node()
        executor = make_executor()
        executor.add_node(node)
        while rclpy.ok() and not getattr(node, 'finished', False):
            executor.spin_once(timeout_sec=SPIN_TIMEOUT)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigError as e:
        print(f'error: {e}', file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
