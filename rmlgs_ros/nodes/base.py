"""What every RMLGS node shares: the executor, the base node and the process loop."""

from __future__ import annotations

import os
import re
import sys
import time
from typing import Callable, Optional

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rclpy.utilities import remove_ros_args
from rmlgs_ros.core.files import read_journal
from rmlgs_ros.lifecycle import (die_with_parent, end_within, EXIT_CONFIG, EXIT_IO, ORPHAN_GRACE,
                                 StopRequest)
from rmlgs_ros.nodes.config import usage
from rmlgs_ros.nodes.graph import GRAPH_CHECK_PERIOD, names_taken, NEWCOMER_AGE, refuse_duplicate
from rmlgs_ros.nodes.parameters import ConfigError, Parameters

try:  # Jazzy (7.1.4+) and Kilted; Humble has none
    from rclpy.experimental import EventsExecutor
except ImportError:  # pragma: no cover - depends on the distribution
    EventsExecutor = None

SPIN_TIMEOUT = 0.1  # seconds; nothing spins without a timeout (rclpy 9.1.2's EventsExecutor)
WARN_PERIOD = 5.0  # seconds between repeats of a warning about bad input
BEHIND = 2  # steps a resumed journal may be behind the run's records (the step in flight)


def make_executor(context=None):
    """Return the fastest executor there is: EventsExecutor, else SingleThreadedExecutor."""
    cls = EventsExecutor or SingleThreadedExecutor
    return cls(context=context)


def spin_for(executor, timeout_sec: float = SPIN_TIMEOUT, until: Optional[Future] = None):
    """
    Run callbacks as they come for ``timeout_sec`` seconds, or until ``until`` is done.

    One call serves every callback that comes meanwhile: ``spin_once`` serves one and returns,
    and the EventsExecutor pays for each return to Python (on a loaded machine each one also
    gives the CPU away): a good part of a step. Always with a timeout (Kilted).
    """
    executor.spin_until_future_complete(until if until is not None else Future(),
                                        timeout_sec=timeout_sec)


class RmlgsNode(Node):
    """
    A node of the step loop, named ``kind`` by default, with the parameters of its kind.

    It counts and warns (rate-limited) about what it drops. A callback that cannot write a file
    (a full disk) ends it: the error is kept in ``failure``, no callback runs after it, and
    ``run`` says it in one line (exit 74).
    """

    def __init__(self, kind: str, **kwargs):
        super().__init__(kwargs.pop('node_name', kind), **kwargs)
        self.dropped = 0
        self.failure: Optional[OSError] = None
        self.parameters = Parameters(self, kind)

    def create_subscription(self, msg_type, topic, callback, qos_profile, **kwargs):
        """Create a subscription whose callback ends the node cleanly on an ``OSError``."""
        def guarded(msg):
            if self.failure is None:
                try:
                    callback(msg)
                except OSError as e:
                    self.failure = e
        return super().create_subscription(msg_type, topic, guarded, qos_profile, **kwargs)

    @property
    def config(self) -> dict:
        """Return the current parameters: each group's dataclass (``config[prefix]``)."""
        return self.parameters.config

    @property
    def brigade(self) -> bool:
        """Whether ``experiment.credit`` is the bucket brigade."""
        return self.config['experiment'].credit == 'bucket_brigade'

    def _drop(self, why: str) -> None:
        self.dropped += 1
        self.get_logger().warning(why, throttle_duration_sec=WARN_PERIOD)

    def close(self) -> None:
        """Finish before the node is destroyed (nothing to do by default)."""


def refuse_behind(node: Node, step: int) -> None:
    """Refuse (``ConfigError``) to go on at ``step``, behind the run (``checkpoint.run_step``)."""
    run_step = node.config['checkpoint'].run_step
    if step + BEHIND < run_step:
        raise ConfigError(f'{node.get_name()}: resumed at step {step}, the run is at step '
                          f'{run_step}: parameter checkpoint.path: the journal lost '
                          f'{run_step - step} steps, the run cannot go on')


def resume_journal(node: Node, path: str, keep: int, restore: Callable[[dict], object]):
    """
    Return the journal's entries up to the newest one ``restore`` takes, and what it returned.

    One it refuses (``ValueError``, ``KeyError``, ``TypeError``) is logged, the one before tried;
    none, or a journal that cannot be read: ``ConfigError`` (no fresh start mid-run).
    """
    def refusal(why) -> ConfigError:
        return ConfigError(f'{node.get_name()}: parameter checkpoint.path: {why}: refusing to '
                           f'start fresh in the middle of a run')
    try:
        entries = read_journal(path, keep)
    except ValueError as e:
        raise refusal(e) from None
    for i in range(len(entries) - 1, -1, -1):
        try:
            taken = restore(entries[i])
        except (ValueError, KeyError, TypeError) as e:
            node.get_logger().error(f'checkpoint entry refused, trying the one before: {e}')
            continue
        return entries[:i + 1], taken
    raise refusal(f'{path}: no valid state')


def answer_arguments(args=None) -> Optional[int]:
    """
    Answer the arguments outside ``--ros-args``: return None if there are none (start the node).

    ``-h``/``--help`` prints the usage and the parameters of the node kind the executable is
    named after (setup.py's entry points), exit 0; anything else, and ROS arguments that rcl
    cannot parse (a bad ``-p`` or parameter file), are refused in one line (exit 2).
    """
    argv = sys.argv if args is None else args
    kind = os.path.basename(argv[0]) if argv else 'node'
    try:
        rest = remove_ros_args(argv)[1:]
    except _rclpy.RCLError as e:
        reason = re.sub(r', at \S+:\d+', '', str(e))
        print(f'error: invalid ROS arguments: {reason}', file=sys.stderr)
        return EXIT_CONFIG
    if not rest:
        return None
    if '-h' in rest or '--help' in rest:
        print(usage(kind))
        return 0
    print(f'error: {kind}: unrecognized argument {rest[0]!r} (see {kind} --help)', file=sys.stderr)
    return EXIT_CONFIG


def run(make_node: Callable[[], Node], args=None) -> int:
    """
    Run one node until Ctrl-C, SIGTERM or shutdown; return the exit status.

    SIGINT and SIGTERM only set a flag (``StopRequest``): the callback that runs finishes, and
    the node is closed and destroyed between two spins, so a stop never lands in the middle of a
    checkpoint or a publish (exit 0); its files written, it has ORPHAN_GRACE seconds to leave the
    middleware before the kernel ends it. A node started by hand refuses to start where one of its
    name runs already (seen within GRAPH_WAIT before it spins, or while it is younger than
    NEWCOMER_AGE); a supervised one leaves that to its supervisor and dies with it. A bad
    parameter, a taken name, an unknown argument (``answer_arguments``): one line, exit 2; a
    file that cannot be written: one line, exit 74.
    """
    if (answer := answer_arguments(args)) is not None:
        return answer
    code, node, supervised = 0, None, False
    with StopRequest() as stop:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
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
                if getattr(node, 'failure', None) is not None:
                    raise node.failure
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
                code = close(node, code)
            rclpy.try_shutdown()
    return code


def close(node: Node, code: int) -> int:
    """Write the node's files, then destroy it within ORPHAN_GRACE; return the exit status."""
    try:
        node.close()
    except OSError as e:
        if not code:  # the error that stopped it is said already
            print(f'error: {node.get_name()}: {e}', file=sys.stderr)
        code = code or EXIT_IO
    end_within(ORPHAN_GRACE)  # its files written, a stopped node is not DDS's to hold
    node.destroy_node()
    return code
