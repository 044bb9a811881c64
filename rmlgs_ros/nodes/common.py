"""What every RMLGS node shares: the executor, parameter helpers, the base node, its loop."""

from __future__ import annotations

import dataclasses
import sys
from typing import Callable, Dict, Optional

from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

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


_TYPES = {'bool': ParameterType.PARAMETER_BOOL, 'int': ParameterType.PARAMETER_INTEGER,
          'float': ParameterType.PARAMETER_DOUBLE, 'str': ParameterType.PARAMETER_STRING}


def declare_params(node: Node, prefix: str, cls, docs: Dict[str, str], read_only=(),
                   to_ros: Optional[Dict[str, Callable]] = None):
    """Declare one parameter per field of dataclass ``cls`` as ``prefix.field``; return values."""
    to_ros = to_ros or {}
    defaults = cls()
    values = {}
    for f in dataclasses.fields(cls):
        default = getattr(defaults, f.name)
        default = to_ros[f.name](default) if f.name in to_ros else default
        descriptor = ParameterDescriptor(description=docs.get(f.name, ''),
                                         read_only=f.name in read_only)
        if f.type in _TYPES:
            descriptor.type = _TYPES[f.type]
        values[f.name] = node.declare_parameter(f'{prefix}.{f.name}', default, descriptor).value
    return values


def reject_or_apply(build: Callable[[dict], object], prefix: str, current: dict, params,
                    apply: Callable[[object], None]) -> SetParametersResult:
    """Validate run-time changes to ``prefix.*`` by building the new config; apply it or refuse."""
    changes = {p.name[len(prefix) + 1:]: p.value for p in params
               if p.name.startswith(prefix + '.')}
    if not changes:
        return SetParametersResult(successful=True)
    try:
        config = build({**current, **changes})
    except (ValueError, TypeError) as e:
        return SetParametersResult(successful=False, reason=str(e))
    current.update(changes)
    apply(config)
    return SetParametersResult(successful=True)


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
    rclpy.init(args=args)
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
