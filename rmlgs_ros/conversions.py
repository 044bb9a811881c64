"""
Every conversion between the step loop's messages and the core's values, pure and strict.

Modelled on pyrobosim's ``ros_conversions.py``: ``x_to_ros`` builds a message, ``x_from_ros``
reads one back and raises ``ValueError`` (naming what is wrong) for anything malformed: a wrong
length, an out-of-range value, a bit other than 0/1, NaN or infinity, a step above ``MAX_STEP``.
Nothing else in the package builds or reads these messages (the types are in
``rmlgs_ros.contract``).

The step is one integer, 0 to ``MAX_STEP`` (2**31 - 1), everywhere:

- ``std_msgs/UInt32MultiArray`` (observation, ``<lcs>/input``, ``<lcs>/action``, step_done):
  element 0 is the step, then the bits, one element each (0 or 1).
- ``std_msgs/Float64MultiArray`` (``<lcs>/reward``): ``[step, reward]``, the step an exact
  integer; performance_data: element 0 is the step.
- episode (``UInt32MultiArray``): ``[episode, outcome, steps, end_step]``, ``end_step`` the step
  the episode ended in; ``outcome`` 0 goal, 1 caught, 2 stopped (``OUTCOMES``: the world's
  last message, the run ended in this episode).
- geometry_msgs (world_state ``PoseArray``, ``<lcs>/cmd_move`` ``TwistStamped``):
  ``header.stamp.sec`` = the step, ``nanosec`` 0 (one step is one second of simulated time).

Each array carries a labelled ``MultiArrayLayout``: one dimension whose label names the elements
in order (``step,emergency,north,east,south,west``), so ``ros2 topic echo`` and plotting tools
show what each number is. A message read back may carry that layout or none (``ros2 topic pub``
with YAML); any other layout is refused.
"""

from __future__ import annotations

from array import array
import math
from typing import Dict, Optional, Sequence, Tuple

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseArray, TwistStamped
from rmlgs_ros.core.reinforcement import MEASURES
from std_msgs.msg import (Float64MultiArray, MultiArrayDimension, MultiArrayLayout,
                          UInt32MultiArray)

MAX_STEP = 2 ** 31 - 1
FRAME = 'grid'
# The episode's outcome as a number: its index here. 'stopped': the world's last message, the
# run ended in this episode (so a reader knows it has every ended episode before it).
OUTCOMES = ('goal', 'caught', 'stopped')
DIRECTION_FIELDS = ('north', 'east', 'south', 'west')


def _layout(fields: Sequence[str]) -> MultiArrayLayout:
    n = len(fields)
    return MultiArrayLayout(dim=[MultiArrayDimension(label=','.join(fields), size=n, stride=n)])


# The element names of each array, and their layouts: defined once, here.
FIELDS = {
    'observation': ('step', 'emergency', *DIRECTION_FIELDS),
    'direction': ('step', *DIRECTION_FIELDS),          # LCS-1/2 input, LCS-1/2 action
    'switch': ('step', 'lcs_2'),                       # LCS-C's action: 0 LCS-1, 1 LCS-2
    'reward': ('step', 'reward'),
    'episode': ('episode', 'outcome', 'steps', 'end_step'),
    'step_done': ('step',),
    'grant': ('reader', 'allowed'),
    'performance': ('step', *(f'{m}_{k}' for m in MEASURES for k in ('all', 'last50')),
                    'episodes', 'caught', 'catch_rate'),
}
LAYOUTS = {name: _layout(fields) for name, fields in FIELDS.items()}


def bits_fields(length: int) -> str:
    """Return the name of the layout of a bit message of ``length`` bits."""
    return {5: 'observation', 4: 'direction', 1: 'switch'}.get(length, f'bits{length}')


def _layout_for(length: int) -> MultiArrayLayout:
    name = bits_fields(length)
    if name not in LAYOUTS:
        LAYOUTS[name] = _layout(('step', *(f'b{i}' for i in range(length))))
    return LAYOUTS[name]


def _check_layout(msg, expected: MultiArrayLayout, what: str) -> None:
    layout = msg.layout
    if not layout.dim and not layout.data_offset:
        return
    if layout.data_offset or len(layout.dim) != 1 or layout.dim[0].label != expected.dim[0].label \
            or layout.dim[0].size != expected.dim[0].size:
        raise ValueError(f'{what}: layout {[d.label for d in layout.dim]} is not '
                         f'[{expected.dim[0].label!r}]')


def _step(value, what: str) -> int:
    if isinstance(value, float):
        if not math.isfinite(value) or not value.is_integer():
            raise ValueError(f'{what}: step {value!r} is not an integer')
        value = int(value)
    if not 0 <= value <= MAX_STEP:
        raise ValueError(f'{what}: step {value} is out of range (0 to {MAX_STEP})')
    return int(value)


def _check_step_arg(step: int) -> int:
    if isinstance(step, bool) or not isinstance(step, int) or not 0 <= step <= MAX_STEP:
        raise ValueError(f'step {step!r} is out of range (0 to {MAX_STEP})')
    return step


# --- bits: observation, input, action --------------------------------------------------------

def bits_to_ros(step: int, bits: str) -> UInt32MultiArray:
    """Return the message of a step's bits (an observation, an input or an action)."""
    _check_step_arg(step)
    if not bits or bits.strip('01'):
        raise ValueError(f'bits {bits!r} are not 0/1')
    msg = UInt32MultiArray()
    msg.layout = _layout_for(len(bits))
    msg.data = array('I', (step, *(c == '1' for c in bits)))
    return msg


def bits_from_ros(msg: UInt32MultiArray, length: int) -> Tuple[int, str]:
    """Return ``(step, bits)`` of a bit message of ``length`` bits; raise ``ValueError``."""
    data = msg.data
    if len(data) != length + 1:
        raise ValueError(f'{len(data)} elements: expected the step and {length} bits')
    _check_layout(msg, _layout_for(length), 'bits')
    values = data[1:]
    if any(v > 1 for v in values):
        raise ValueError(f'bits {list(values)} are not 0/1')
    return _step(data[0], 'bits'), ''.join('1' if v else '0' for v in values)


# --- reward -------------------------------------------------------------------------------------

def reward_to_ros(step: int, reward: float) -> Float64MultiArray:
    """Return the message of the reward (> 0) or punishment (< 0) for ``step``."""
    _check_step_arg(step)
    if not math.isfinite(reward):
        raise ValueError(f'reward {reward!r} is not finite')
    msg = Float64MultiArray()
    msg.layout = LAYOUTS['reward']
    msg.data = array('d', (step, reward))
    return msg


def reward_from_ros(msg: Float64MultiArray, limit: float = math.inf) -> Tuple[int, float]:
    """Return ``(step, reward)``; raise ``ValueError`` if malformed, not finite or > ``limit``."""
    data = msg.data
    if len(data) != 2:
        raise ValueError(f'{len(data)} elements: expected [step, reward]')
    _check_layout(msg, LAYOUTS['reward'], 'reward')
    step, reward = _step(data[0], 'reward'), float(data[1])
    if not math.isfinite(reward) or abs(reward) > limit:
        raise ValueError(f'reward {reward!r} refused: not finite or above {limit}')
    return step, reward


# --- step_done ----------------------------------------------------------------------------------

def step_done_to_ros(step: int) -> UInt32MultiArray:
    """Return the message saying that ``step`` is recorded."""
    _check_step_arg(step)
    msg = UInt32MultiArray()
    msg.layout = LAYOUTS['step_done']
    msg.data = array('I', (step,))
    return msg


def step_done_from_ros(msg: UInt32MultiArray) -> int:
    """Return the recorded step; raise ``ValueError`` if malformed."""
    if len(msg.data) != 1:
        raise ValueError(f'{len(msg.data)} elements: expected [step]')
    _check_layout(msg, LAYOUTS['step_done'], 'step_done')
    return _step(msg.data[0], 'step_done')


# --- grant (flow control: how far a reader lets the world run) ---------------------------------

def grant_to_ros(reader: int, allowed: int) -> UInt32MultiArray:
    """Return the message of ``reader`` allowing the world to run up to step ``allowed``."""
    _check_step_arg(allowed)
    msg = UInt32MultiArray()
    msg.layout = LAYOUTS['grant']
    msg.data = array('I', (reader, allowed))
    return msg


def grant_from_ros(msg: UInt32MultiArray) -> Tuple[int, int]:
    """Return ``(reader, allowed)``; raise ``ValueError`` if malformed."""
    if len(msg.data) != 2:
        raise ValueError(f'{len(msg.data)} elements: expected [reader, allowed]')
    _check_layout(msg, LAYOUTS['grant'], 'grant')
    return int(msg.data[0]), _step(msg.data[1], 'grant')


# --- episode ------------------------------------------------------------------------------------

def episode_to_ros(episode: int, outcome: str, steps: int, end_step: int) -> UInt32MultiArray:
    """Return the message of an ended episode (``outcome`` 'goal' or 'caught')."""
    _check_step_arg(end_step)
    msg = UInt32MultiArray()
    msg.layout = LAYOUTS['episode']
    msg.data = array('I', (episode, OUTCOMES.index(outcome), steps, end_step))
    return msg


def episode_from_ros(msg: UInt32MultiArray) -> dict:
    """Return ``{'episode', 'outcome', 'steps', 'end_step'}``; raise ``ValueError`` if bad."""
    data = msg.data
    if len(data) != 4:
        raise ValueError(f'{len(data)} elements: expected {list(FIELDS["episode"])}')
    _check_layout(msg, LAYOUTS['episode'], 'episode')
    episode, outcome, steps, end_step = data
    if outcome >= len(OUTCOMES):
        raise ValueError(f'episode outcome {outcome}: expected 0 goal, 1 caught or 2 stopped')
    end_step = _step(end_step, 'episode')
    if episode > MAX_STEP or steps > end_step + 1 \
            or (steps < 1 and OUTCOMES[outcome] != 'stopped'):
        raise ValueError(f'episode {episode} of {steps} steps ending at step {end_step}: '
                         'out of range')
    return {'episode': int(episode), 'outcome': OUTCOMES[outcome], 'steps': int(steps),
            'end_step': end_step}


# --- performance --------------------------------------------------------------------------------

def performance_to_ros(step: int, summary: dict) -> Float64MultiArray:
    """Return the labelled numbers of a ``ReinforcementProgram.summary()`` (NaN: none yet)."""
    def number(v):
        return math.nan if v is None else float(v)

    values = [float(_check_step_arg(step))]
    for name in MEASURES:
        p = summary['performance'][name]
        values += [number(p['cumulative']), number(p['last_block'])]
    values += [summary['episodes'], summary['caught'], number(summary['catch_rate'])]
    msg = Float64MultiArray()
    msg.layout = LAYOUTS['performance']
    msg.data = array('d', values)
    return msg


def performance_from_ros(msg: Float64MultiArray) -> dict:
    """Return ``{'step', <measure>: (all, last50), 'episodes', 'caught', 'catch_rate'}``."""
    fields = FIELDS['performance']
    data = list(msg.data)
    if len(data) != len(fields):
        raise ValueError(f'{len(data)} elements: expected {len(fields)} ({", ".join(fields)})')
    _check_layout(msg, LAYOUTS['performance'], 'performance')

    def fraction(v):
        if math.isnan(v):
            return None
        if not 0.0 <= v <= 1.0:
            raise ValueError(f'performance: {v!r} is not a proportion')
        return v

    result: Dict[str, object] = {'step': _step(data[0], 'performance')}
    for i, name in enumerate(MEASURES):
        result[name] = (fraction(data[1 + 2 * i]), fraction(data[2 + 2 * i]))
    episodes, caught = data[-3], data[-2]
    if not all(math.isfinite(v) and v.is_integer() and 0 <= v for v in (episodes, caught)) \
            or caught > episodes:
        raise ValueError(f'performance: episodes {episodes}, caught {caught}')
    result.update(episodes=int(episodes), caught=int(caught), catch_rate=fraction(data[-1]))
    return result


def performance_line(step: int, summary: dict) -> str:
    """Return the labelled line of ``/performance`` for people (nothing parses it)."""
    def fmt(value: Optional[float]) -> str:
        return '-' if value is None else f'{value:.3f}'

    parts = [f'step={step}']
    for name in MEASURES:
        p = summary['performance'][name]
        parts.append(f'{name}: all={fmt(p["cumulative"])} last50={fmt(p["last_block"])}')
    parts.append(f'episodes={summary["episodes"]} caught={summary["caught"]} '
                 f'catch_rate={fmt(summary["catch_rate"])}')
    return ' | '.join(parts)


# --- geometry: the world's state and the motion command ----------------------------------------

def stamp(step: int) -> Time:
    """Return the simulated time of ``step``: one step is one second."""
    return Time(sec=_check_step_arg(step), nanosec=0)


def step_of(header) -> int:
    """Return the step a stamped message belongs to; raise ``ValueError`` if it is none."""
    if header.stamp.nanosec:
        raise ValueError(f'stamp {header.stamp.sec}.{header.stamp.nanosec:09d} is not a step')
    return _step(header.stamp.sec, 'stamp')


def _cell(x: float, y: float) -> Tuple[int, int]:
    if not (math.isfinite(x) and math.isfinite(y) and x.is_integer() and y.is_integer()
            and 0 <= x <= MAX_STEP and 0 <= y <= MAX_STEP):
        raise ValueError(f'pose ({x}, {y}) is not a cell')
    return int(x), int(y)


def state_to_ros(step: int, state: dict) -> PoseArray:
    """Return a world state as a PoseArray: the goal, the light, then each robot."""
    msg = PoseArray()
    msg.header.stamp = stamp(step)
    msg.header.frame_id = FRAME
    poses = []
    for x, y in [state['goal'], state['light'], *state['robots']]:
        pose = Pose()
        pose.position.x, pose.position.y = float(x), float(y)
        pose.orientation.w = 1.0
        poses.append(pose)
    msg.poses = poses
    return msg


def state_from_ros(msg: PoseArray) -> Tuple[int, dict]:
    """Return ``(step, {'goal', 'light', 'robots'})``; raise ``ValueError`` if malformed."""
    if not 3 <= len(msg.poses) <= 2 + 3:
        raise ValueError(f'{len(msg.poses)} poses: expected goal, light and 1 to 3 robots')
    cells = [_cell(p.position.x, p.position.y) for p in msg.poses]
    return step_of(msg.header), {'goal': cells[0], 'light': cells[1], 'robots': cells[2:]}


def move_to_ros(step: int, move: Tuple[int, int], cells: int) -> TwistStamped:
    """Return a move (unit dx, dy) of ``cells`` cells as a TwistStamped, in cells per step."""
    msg = TwistStamped()
    msg.header.stamp = stamp(step)
    msg.header.frame_id = FRAME
    msg.twist.linear.x = float(move[0] * cells)
    msg.twist.linear.y = float(move[1] * cells)
    return msg


def move_from_ros(msg: TwistStamped, max_cells: int) -> Tuple[int, Tuple[int, int], int]:
    """Return ``(step, (dx, dy), cells)`` of a motion command; raise ``ValueError`` if no move."""
    x, y = msg.twist.linear.x, msg.twist.linear.y
    rest = (msg.twist.linear.z, msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z)
    ok = all(math.isfinite(v) and float(v).is_integer() and abs(v) <= max_cells
             for v in (x, y)) and not any(rest)
    cells = int(max(abs(x), abs(y))) if ok else 0
    if not ok or (x and abs(x) != cells) or (y and abs(y) != cells):
        raise ValueError(f'motion command ({x}, {y}) is not a move of up to {max_cells} cells')
    sign = (int(x > 0) - int(x < 0), int(y > 0) - int(y < 0))
    return step_of(msg.header), sign, cells
