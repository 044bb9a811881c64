"""What every RMLGS node shares: topic names, QoS profiles, the executor, conversions, params."""

from __future__ import annotations

import dataclasses
import re
import sys
from typing import Callable, Tuple

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseArray, TwistStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rmlgs_ros.nodes.params import build, name_of, to_ros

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
