"""What every RMLGS node shares: topic names, QoS profiles, the executor, conversions, params."""

from __future__ import annotations

import collections
import dataclasses
import sys
import time
from typing import Callable, Dict, Optional, Tuple

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseArray, TwistStamped
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rmlgs_ros.processes import die_with_parent, EXIT_CONFIG, EXIT_IO, StopRequest

try:  # Jazzy (7.1.4+) and Kilted; Humble has none
    from rclpy.experimental import EventsExecutor
except ImportError:  # pragma: no cover - depends on the distribution
    EventsExecutor = None

# Topics (relative names, so namespaces and remapping work).
OBSERVATION = 'observation'
WORLD_STATE = 'world_state'
EPISODE = 'episode'
PERFORMANCE = 'performance'
STEP_RECORD = 'step_record'
LCS_NAMES = ('lcs_c', 'lcs_1', 'lcs_2')


def lcs_topic(lcs: str, what: str) -> str:
    """Return one LCS's topic: ``input``, ``action``, ``reward`` or ``cmd_move``."""
    return f'{lcs}/{what}'


# QoS profiles, named here once.
STEP_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
# Records are kept for a late subscriber: one that matched after step 0 still gets every step.
RECORD_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL,
                        history=HistoryPolicy.KEEP_LAST)
# Episode events too: a restarted trainer still counts an episode that ended while it was down.
EVENT_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL,
                       history=HistoryPolicy.KEEP_LAST)
STATUS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)

GRAPH_WAIT = 1.5  # seconds a node started by hand watches the graph for its name, before spinning
NEWCOMER_AGE = 6.0  # seconds: a node this young that meets its name refuses (discovery is slow)
GRAPH_CHECK_PERIOD = 0.5  # seconds between later looks for a node of the same name
SPIN_TIMEOUT = 0.1  # seconds; nothing spins without a timeout (rclpy 9.1.2's EventsExecutor)
WARN_PERIOD = 5.0  # seconds between repeats of a warning about bad input
FRAME = 'grid'


def make_executor(context=None):
    """Return the fastest executor there is: EventsExecutor, else SingleThreadedExecutor."""
    cls = EventsExecutor or SingleThreadedExecutor
    return cls(context=context)


def stamp(step: int) -> Time:
    """Return the simulated time of ``step``: one step is one second."""
    return Time(sec=int(step), nanosec=0)


def step_of(header) -> int:
    """Return the step a stamped message belongs to."""
    if header.stamp.nanosec or header.stamp.sec < 0:
        raise ValueError(f'stamp {header.stamp.sec}.{header.stamp.nanosec:09d} is not a step')
    return header.stamp.sec


def state_to_msg(step: int, state: dict) -> PoseArray:
    """Convert a world state to a PoseArray: the goal, the light, then each robot."""
    msg = PoseArray()
    msg.header.stamp = stamp(step)
    msg.header.frame_id = FRAME
    for x, y in [state['goal'], state['light'], *state['robots']]:
        pose = Pose()
        pose.position.x, pose.position.y = float(x), float(y)
        pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


def msg_to_state(msg: PoseArray) -> Tuple[int, dict]:
    """Convert a PoseArray to ``(step, {'goal', 'light', 'robots'})`` or raise ValueError."""
    cells = []
    for pose in msg.poses:
        x, y = pose.position.x, pose.position.y
        if not (float(x).is_integer() and float(y).is_integer()):
            raise ValueError(f'pose ({x}, {y}) is not a cell')
        cells.append((int(x), int(y)))
    if len(cells) < 3:
        raise ValueError(f'{len(cells)} poses: expected goal, light and robots')
    return step_of(msg.header), {'goal': cells[0], 'light': cells[1], 'robots': cells[2:]}


def move_to_msg(step: int, move: Tuple[int, int], cells: int) -> TwistStamped:
    """Convert a move (unit dx, dy) of ``cells`` cells to a TwistStamped, in cells per step."""
    msg = TwistStamped()
    msg.header.stamp = stamp(step)
    msg.header.frame_id = FRAME
    msg.twist.linear.x = float(move[0] * cells)
    msg.twist.linear.y = float(move[1] * cells)
    return msg


def msg_to_move(msg: TwistStamped, max_cells: int) -> Tuple[int, Tuple[int, int], int]:
    """Convert a TwistStamped to ``(step, (dx, dy), cells)``; raise ``ValueError`` if no move."""
    x, y = msg.twist.linear.x, msg.twist.linear.y
    rest = (msg.twist.linear.z, msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z)
    ok = all(float(v).is_integer() and abs(v) <= max_cells for v in (x, y)) and not any(rest)
    cells = int(max(abs(x), abs(y))) if ok else 0
    if not ok or (x and abs(x) != cells) or (y and abs(y) != cells):
        raise ValueError(f'motion command ({x}, {y}) is not a move of up to {max_cells} cells')
    sign = (int(x > 0) - int(x < 0), int(y > 0) - int(y < 0))
    return step_of(msg.header), sign, cells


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


def names_taken(node: Node, names=None, wait: float = GRAPH_WAIT, until=None) -> list:
    """
    Return which of ``names`` (default: the node's own) other nodes of its namespace hold.

    Discovery takes a moment: the graph is watched for up to ``wait`` seconds (no spinning
    needed), ``until()`` called between looks (it may raise to give up).
    """
    names = list(names or [node.get_name()])
    own, namespace = node.get_name(), node.get_namespace()
    deadline = time.monotonic() + wait
    while True:
        present = collections.Counter(n for n, ns in node.get_node_names_and_namespaces()
                                      if ns == namespace)
        taken = [n for n in names if present[n] > (n == own)]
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
    node = None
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
                executor.spin_once(timeout_sec=SPIN_TIMEOUT)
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
            if node is not None:
                try:
                    node.close()
                except OSError as e:
                    print(f'error: {node.get_name()}: {e}', file=sys.stderr)
                    code = code or EXIT_IO
                node.destroy_node()
            rclpy.try_shutdown()
    return code
