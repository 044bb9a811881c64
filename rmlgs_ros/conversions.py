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
  integer; ``lcs_c/payment`` (the bucket brigade): ``[step, amount]``; performance_data:
  element 0 is the step (the hierarchy's measures, or the flat run's ``flat`` and ``system``);
  ``<lcs>/population``: ``[cycle, step, size, ...]`` (``POPULATION_FIELDS`` without ``lcs``:
  the topic names it), the counts exact integers.
- applied (``Int32MultiArray``): ``[step, dx, dy, robot_x, robot_y, light_x, light_y]``, the
  move the world applied in cells and where the active robot and the light ended.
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
import os
from typing import Dict, Sequence, Tuple

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, PoseArray, Quaternion, Twist, TwistStamped, Vector3
from rmlgs_ros.core.record import MAX_STEP
from rmlgs_ros.core.reinforcement import FLAT_MEASURES, MEASURES
from rmlgs_ros.core.roles import POPULATION_FIELDS
from std_msgs.msg import (Float64MultiArray, Header, Int32MultiArray, MultiArrayDimension,
                          MultiArrayLayout, UInt32MultiArray)

FRAME = 'grid'
# The episode's outcome as a number: its index here. 'stopped': the world's last message, the
# run ended in this episode (so a reader knows it has every ended episode before it).
OUTCOMES = ('goal', 'caught', 'stopped')
DIRECTION_FIELDS = ('north', 'east', 'south', 'west')


# rosidl's optional field checks (Jazzy and later): on or off as the generated classes have them.
_CHECK_FIELDS = os.environ.get('ROS_PYTHON_CHECK_FIELDS', '') == '1'


def _new(cls):
    """
    Return an empty message of ``cls``, for the caller to set every one of its fields.

    The generated ``__init__`` builds a default for each field before taking the given value
    (a ``MultiArrayLayout`` for each array, a ``Point`` and a ``Quaternion`` for each pose, an
    import statement each): most of what a dozen messages a step would cost. The fields are
    then set through the class's own properties, which check them as the class does.
    """
    msg = cls.__new__(cls)
    try:
        msg._check_fields = _CHECK_FIELDS
    except AttributeError:  # Humble's classes have no field checks
        pass
    return msg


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
    'applied': ('step', 'dx', 'dy', 'robot_x', 'robot_y', 'light_x', 'light_y'),
    'performance': ('step', *(f'{m}_{k}' for m in MEASURES for k in ('all', 'last50')),
                    'episodes', 'caught', 'catch_rate'),
    'performance_flat': ('step', *(f'{m}_{k}' for m in FLAT_MEASURES for k in ('all', 'last50')),
                         'episodes', 'caught', 'catch_rate'),
    'payment': ('step', 'amount'),
    'population': tuple(f for f in POPULATION_FIELDS if f != 'lcs'),
}
# The measures of each performance layout (the hierarchy's, the flat architecture's).
PERFORMANCE_MEASURES = {'performance': MEASURES, 'performance_flat': FLAT_MEASURES}
LAYOUTS = {name: _layout(fields) for name, fields in FIELDS.items()}


_BITS_LAYOUTS = {5: 'observation', 4: 'direction', 1: 'switch'}  # bits -> layout name


def _bits_layout(length: int) -> MultiArrayLayout:
    """Return the layout of a bit message of ``length`` bits (another length: b0, b1, ...)."""
    name = _BITS_LAYOUTS.get(length, f'bits{length}')
    if name not in LAYOUTS:
        LAYOUTS[name] = _layout(('step', *(f'b{i}' for i in range(length))))
    return LAYOUTS[name]


def _check_layout(msg, expected: MultiArrayLayout, what: str) -> None:
    layout = msg.layout
    dim = layout.dim
    if not dim and not layout.data_offset:
        return
    want = expected.dim[0]
    if layout.data_offset or len(dim) != 1 or dim[0].label != want.label \
            or dim[0].size != want.size:
        found = [(d.label, d.size) for d in dim]
        raise ValueError(f'{what}: layout {found} (label, size) is not {[(want.label, want.size)]}'
                         + (f', data_offset {layout.data_offset}' if layout.data_offset else ''))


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
    msg = _new(UInt32MultiArray)
    msg.layout = _bits_layout(len(bits))
    msg.data = array('I', (step, *map(int, bits)))
    return msg


def bits_from_ros(msg: UInt32MultiArray, length: int) -> Tuple[int, str]:
    """Return ``(step, bits)`` of a bit message of ``length`` bits; raise ``ValueError``."""
    data = msg.data
    if len(data) != length + 1:
        raise ValueError(f'{len(data)} elements: expected the step and {length} bits')
    _check_layout(msg, _bits_layout(length), 'bits')
    values = data.tolist()[1:]
    if max(values, default=0) > 1:
        raise ValueError(f'bits {values} are not 0/1')
    return _step(data[0], 'bits'), ''.join(map(str, values))


# --- reward and payment: [step, value] ----------------------------------------------------------

def _value_to_ros(step: int, value: float, name: str) -> Float64MultiArray:
    _check_step_arg(step)
    if not math.isfinite(value):
        raise ValueError(f'{name} {value!r} is not finite')
    msg = _new(Float64MultiArray)
    msg.layout = LAYOUTS[name]
    msg.data = array('d', (step, value))
    return msg


def _value_from_ros(msg: Float64MultiArray, limit: float, name: str) -> Tuple[int, float]:
    data = msg.data
    if len(data) != 2:
        raise ValueError(f'{len(data)} elements: expected [{", ".join(FIELDS[name])}]')
    _check_layout(msg, LAYOUTS[name], name)
    step, value = _step(data[0], name), float(data[1])
    if not math.isfinite(value) or abs(value) > limit:
        raise ValueError(f'{name} {value!r} refused: not finite or above {limit}')
    return step, value


def reward_to_ros(step: int, reward: float) -> Float64MultiArray:
    """Return the message of the reward (> 0) or punishment (< 0) for ``step``."""
    return _value_to_ros(step, reward, 'reward')


def reward_from_ros(msg: Float64MultiArray, limit: float = math.inf) -> Tuple[int, float]:
    """Return ``(step, reward)``; raise ``ValueError`` if malformed, not finite or > ``limit``."""
    return _value_from_ros(msg, limit, 'reward')


def payment_to_ros(step: int, amount: float) -> Float64MultiArray:
    """Return the message of what the acting LCS's winner pays LCS-C's for ``step``."""
    return _value_to_ros(step, amount, 'payment')


def payment_from_ros(msg: Float64MultiArray, limit: float = math.inf) -> Tuple[int, float]:
    """Return ``(step, amount)``; raise ``ValueError`` if malformed, not finite or > ``limit``."""
    return _value_from_ros(msg, limit, 'payment')


# --- population (a sample of an LCS's store) ---------------------------------------------------

def population_to_ros(row: dict) -> Float64MultiArray:
    """Return the message of an ``experiment.population_row`` (its ``lcs`` is the topic's)."""
    msg = Float64MultiArray()
    msg.layout = LAYOUTS['population']
    values = [row[f] for f in FIELDS['population']]
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
               for v in values):
        raise ValueError(f'population row {row!r:.80} has a value that is not a number')
    msg.data = array('d', values)
    return msg


def population_from_ros(msg: Float64MultiArray, lcs: str) -> dict:
    """Return the population row of ``lcs`` in a message; raise ``ValueError`` if malformed."""
    fields = FIELDS['population']
    data = list(msg.data)
    if len(data) != len(fields):
        raise ValueError(f'{len(data)} elements: expected {len(fields)} ({", ".join(fields)})')
    _check_layout(msg, LAYOUTS['population'], 'population')
    row: Dict[str, object] = {'lcs': lcs}
    for name, value in zip(fields, data):
        if name == 'mean_specificity':
            if not 0.0 <= value <= 1.0:
                raise ValueError(f'population: mean_specificity {value!r} is not 0 to 1')
            row[name] = value
        elif not (math.isfinite(value) and value.is_integer() and 0 <= value <= MAX_STEP):
            raise ValueError(f'population: {name} {value!r} is not a count')
        else:
            row[name] = int(value)
    if row['distinct'] > row['size']:
        raise ValueError(f'population: {row["distinct"]} distinct rules of {row["size"]}')
    return row


# --- step_done ----------------------------------------------------------------------------------

def step_done_to_ros(step: int) -> UInt32MultiArray:
    """Return the message saying that ``step`` is recorded."""
    _check_step_arg(step)
    msg = _new(UInt32MultiArray)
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
    msg = _new(UInt32MultiArray)
    msg.layout = LAYOUTS['grant']
    msg.data = array('I', (reader, allowed))
    return msg


def grant_from_ros(msg: UInt32MultiArray) -> Tuple[int, int]:
    """Return ``(reader, allowed)``; raise ``ValueError`` if malformed."""
    if len(msg.data) != 2:
        raise ValueError(f'{len(msg.data)} elements: expected [reader, allowed]')
    _check_layout(msg, LAYOUTS['grant'], 'grant')
    return int(msg.data[0]), _step(msg.data[1], 'grant')


# --- applied (what the world did in a step: the reference for the record) --------------------

def applied_to_ros(step: int, applied: dict) -> Int32MultiArray:
    """Return the message of what the world applied in ``step`` (``record.applied_fields``)."""
    _check_step_arg(step)
    values = (*applied['applied'], *applied['robot_after'], *applied['light_after'])
    if len(values) != 6 or not all(-MAX_STEP <= v <= MAX_STEP for v in values):
        raise ValueError(f'applied {applied!r:.80} is not a move and two cells')
    msg = _new(Int32MultiArray)
    msg.layout = LAYOUTS['applied']
    msg.data = array('i', (step, *values))
    return msg


def applied_from_ros(msg: Int32MultiArray) -> Tuple[int, dict]:
    """Return ``(step, {'applied', 'robot_after', 'light_after'})``; raise ``ValueError``."""
    data = msg.data
    if len(data) != len(FIELDS['applied']):
        raise ValueError(f'{len(data)} elements: expected {list(FIELDS["applied"])}')
    _check_layout(msg, LAYOUTS['applied'], 'applied')
    step, dx, dy, rx, ry, lx, ly = (int(v) for v in data)
    if min(rx, ry, lx, ly) < 0:
        raise ValueError(f'applied: cell ({rx}, {ry}) or ({lx}, {ly}) is off the grid')
    return _step(step, 'applied'), {'applied': [dx, dy], 'robot_after': [rx, ry],
                                    'light_after': [lx, ly]}


# --- episode ------------------------------------------------------------------------------------

def episode_to_ros(episode: int, outcome: str, steps: int, end_step: int) -> UInt32MultiArray:
    """Return the message of an ended episode (``outcome`` 'goal' or 'caught')."""
    _check_step_arg(end_step)
    msg = _new(UInt32MultiArray)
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

def _performance_layout(measures) -> str:
    for name, known in PERFORMANCE_MEASURES.items():
        if tuple(measures) == known:
            return name
    raise ValueError(f'measures {list(measures)}: expected {MEASURES} or {FLAT_MEASURES}')


def performance_to_ros(step: int, summary: dict) -> Float64MultiArray:
    """Return the labelled numbers of a ``ReinforcementProgram.summary()`` (NaN: none yet)."""
    def number(v):
        return math.nan if v is None else float(v)

    layout = _performance_layout(summary['performance'])
    values = [float(_check_step_arg(step))]
    for name in PERFORMANCE_MEASURES[layout]:
        p = summary['performance'][name]
        values += [number(p['cumulative']), number(p['last_block'])]
    values += [summary['episodes'], summary['caught'], number(summary['catch_rate'])]
    msg = _new(Float64MultiArray)
    msg.layout = LAYOUTS[layout]
    msg.data = array('d', values)
    return msg


def performance_from_ros(msg: Float64MultiArray) -> dict:
    """
    Return ``{'step', <measure>: (all, last50), 'episodes', 'caught', 'catch_rate'}``.

    The measures are the hierarchy's or the flat architecture's (told by the length).
    """
    data = list(msg.data)
    layout = next((n for n in PERFORMANCE_MEASURES if len(FIELDS[n]) == len(data)), None)
    if layout is None:
        fields = FIELDS['performance']
        raise ValueError(f'{len(data)} elements: expected {len(fields)} ({", ".join(fields)}) '
                         f'or {len(FIELDS["performance_flat"])} (a flat run)')
    _check_layout(msg, LAYOUTS[layout], 'performance')

    def fraction(v):
        if math.isnan(v):
            return None
        if not 0.0 <= v <= 1.0:
            raise ValueError(f'performance: {v!r} is not a proportion')
        return v

    result: Dict[str, object] = {'step': _step(data[0], 'performance')}
    for i, name in enumerate(PERFORMANCE_MEASURES[layout]):
        result[name] = (fraction(data[1 + 2 * i]), fraction(data[2 + 2 * i]))
    episodes, caught = data[-3], data[-2]
    if not all(math.isfinite(v) and v.is_integer() and 0 <= v for v in (episodes, caught)) \
            or caught > episodes:
        raise ValueError(f'performance: episodes {episodes}, caught {caught}')
    result.update(episodes=int(episodes), caught=int(caught), catch_rate=fraction(data[-1]))
    return result


# --- geometry: the world's state and the motion command ----------------------------------------

def stamp(step: int) -> Time:
    """Return the simulated time of ``step``: one step is one second."""
    time = _new(Time)
    time.sec, time.nanosec = _check_step_arg(step), 0
    return time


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


def _header(step: int) -> Header:
    header = _new(Header)
    header.stamp, header.frame_id = stamp(step), FRAME
    return header


def _vector(cls, x: float = 0.0, y: float = 0.0):
    """Return a Point or a Vector3 (x, y, 0)."""
    vector = _new(cls)
    vector.x, vector.y, vector.z = x, y, 0.0
    return vector


def state_to_ros(step: int, state: dict) -> PoseArray:
    """Return a world state as a PoseArray: the goal, the light, then each robot."""
    msg = _new(PoseArray)
    msg.header = _header(step)
    poses = []
    for x, y in [state['goal'], state['light'], *state['robots']]:
        pose = _new(Pose)
        pose.position = _vector(Point, float(x), float(y))
        pose.orientation = orientation = _new(Quaternion)
        orientation.x, orientation.y, orientation.z, orientation.w = 0.0, 0.0, 0.0, 1.0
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
    msg = _new(TwistStamped)
    msg.header = _header(step)
    msg.twist = twist = _new(Twist)
    twist.linear = _vector(Vector3, float(move[0] * cells), float(move[1] * cells))
    twist.angular = _vector(Vector3)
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
