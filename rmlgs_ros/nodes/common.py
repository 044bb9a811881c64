"""What every RMLGS node shares: topic names, QoS profiles, the executor, conversions, params."""

from __future__ import annotations

import dataclasses
import sys
from typing import Callable, Dict, Optional, Tuple

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseArray, TwistStamped
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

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
