"""What every RMLGS node shares: the executor, parameter helpers, the base node, its loop."""

from __future__ import annotations

import collections
import dataclasses
import re
import sys
import time
from typing import Callable, Optional

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rmlgs_ros.nodes.params import build, name_of, to_ros
from rmlgs_ros.processes import (die_with_parent, end_within, EXIT_CONFIG, EXIT_IO, ORPHAN_GRACE,
                                 StopRequest)

try:  # Jazzy (7.1.4+) and Kilted; Humble has none
    from rclpy.experimental import EventsExecutor
except ImportError:  # pragma: no cover - depends on the distribution
    EventsExecutor = None

GRAPH_WAIT = 1.5  # seconds a node started by hand watches the graph for its name, before spinning
NEWCOMER_AGE = 6.0  # seconds: a node this young that meets its name refuses (discovery is slow)
GRAPH_CHECK_PERIOD = 0.5  # seconds between later looks for a node of the same name
SPIN_TIMEOUT = 0.1  # seconds; nothing spins without a timeout (rclpy 9.1.2's EventsExecutor)
WARN_PERIOD = 5.0  # seconds between repeats of a warning about bad input


def make_executor(context=None):
    """Return the fastest executor there is: EventsExecutor, else SingleThreadedExecutor."""
    cls = EventsExecutor or SingleThreadedExecutor
    return cls(context=context)


def spin_for(executor, timeout_sec: float = SPIN_TIMEOUT, until: Optional[Future] = None):
    """
    Run callbacks as they come for ``timeout_sec`` seconds, or until ``until`` is done.

    One call serves every callback that comes meanwhile: ``spin_once`` serves one and returns,
    and the EventsExecutor pays for each return to Python (on a loaded machine each one also
    gives the CPU away), which was a good part of a step. Always with a timeout (Kilted).
    """
    executor.spin_until_future_complete(until if until is not None else Future(),
                                        timeout_sec=timeout_sec)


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


def names_taken(node: Node, names=None, wait: float = GRAPH_WAIT, until=None, ours=()) -> list:
    """
    Return which of ``names`` (default: the node's own) other nodes of its namespace hold.

    Discovery takes a moment: the graph is watched for up to ``wait`` seconds (no spinning
    needed), ``until()`` called between looks (it may raise to give up). A name in ``ours``
    (nodes this process started) is taken only when it is there twice.
    """
    names = list(names or [node.get_name()])
    own, namespace = node.get_name(), node.get_namespace()
    deadline = time.monotonic() + wait
    while True:
        present = collections.Counter(n for n, ns in node.get_node_names_and_namespaces()
                                      if ns == namespace)
        taken = [n for n in names if present[n] > (n == own or n in ours)]
        if taken or time.monotonic() >= deadline:
            return taken
        if until is not None:
            until()
        time.sleep(0.05)


def refuse_duplicate(node: Node, wait: float = GRAPH_WAIT) -> None:
    """Raise ConfigError if a node of the same name runs in this domain and namespace."""
    if names_taken(node, wait=wait):
        raise ConfigError(
            f'a node named {node.get_fully_qualified_name()} is running already in ROS domain '
            f'{node.context.get_domain_id()}: stop it, or start this one in another namespace '
            '(--ros-args -r __ns:=/other) or domain (ROS_DOMAIN_ID)')


def run(make_node: Callable[[], Node], args=None) -> int:
    """
    Run one node until Ctrl-C, SIGTERM or shutdown; return the exit status.

    SIGINT and SIGTERM only set a flag (``StopRequest``): the callback that runs finishes, and
    the node is closed and destroyed between two spins, so a stop never lands in the middle of a
    checkpoint or a publish (exit 0). A node started by hand refuses to start where one of its
    name runs already (seen within GRAPH_WAIT before it spins, or while it is younger than
    NEWCOMER_AGE); a supervised one leaves that to its supervisor and dies with it. A bad
    parameter, a taken name: one line, exit 2; a file that cannot be written: one line, exit 74.
    """
    code = 0
    node, supervised = None, False
    with StopRequest() as stop:
        try:
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        except _rclpy.RCLError as e:  # --ros-args that rcl cannot parse (a bad -p or params file)
            reason = re.sub(r', at \S+:\d+', '', str(e))
            print(f'error: invalid ROS arguments: {reason}', file=sys.stderr)
            return EXIT_CONFIG
        try:
            supervised = die_with_parent()
            node = make_node()
            if not supervised:
                refuse_duplicate(node)
            executor = make_executor()
            executor.add_node(node)
            born = next_check = time.monotonic()
            while not stop.requested and rclpy.ok() and not getattr(node, 'finished', False):
                spin_for(executor)
                if not supervised and time.monotonic() >= next_check:
                    next_check = time.monotonic() + GRAPH_CHECK_PERIOD
                    if time.monotonic() - born < NEWCOMER_AGE:
                        refuse_duplicate(node, wait=0)  # it was there first
                    elif names_taken(node, wait=0):
                        node.get_logger().warning(
                            f'another node named {node.get_fully_qualified_name()} appeared in '
                            'this domain: it should refuse to start; if it does not, stop it',
                            throttle_duration_sec=60.0)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass  # a Ctrl-C before the handler was in place; a shutdown from elsewhere
        except ConfigError as e:
            print(f'error: {e}', file=sys.stderr)
            code = EXIT_CONFIG
        except OSError as e:  # a checkpoint that cannot be written (a full disk, ...)
            print(f'error: {node.get_name() if node else "node"}: {e}', file=sys.stderr)
            code = EXIT_IO
        finally:
            if supervised:  # a shutdown stuck in DDS must not outlive the supervisor
                end_within(ORPHAN_GRACE)
            if node is not None:
                try:
                    node.close()
                except OSError as e:
                    print(f'error: {node.get_name()}: {e}', file=sys.stderr)
                    code = code or EXIT_IO
                node.destroy_node()
            rclpy.try_shutdown()
    return code
