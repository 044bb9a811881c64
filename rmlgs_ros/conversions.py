"""
Every conversion between the step loop's messages and the core's values, pure and strict.

``x_to_ros`` builds a message, ``x_from_ros`` reads one back and raises ``ValueError`` (naming
what is wrong) for anything malformed. Every array carries a labelled layout (docs/topics.md);
one read back may carry that layout or none. The types are in ``rmlgs_ros.contract``.
"""

from __future__ import annotations

from array import array
import functools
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

    The generated ``__init__`` builds a default for each field first: most of what a dozen
    messages a step would cost. The class's properties still check each field set.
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


def _array(cls, typecode: str, layout: MultiArrayLayout, values):
    msg = _new(cls)
    msg.layout = layout
    msg.data = array(typecode, values)
    return msg


def _data(msg, expected: MultiArrayLayout, what: str):
    """Return the data of an array message of the ``expected`` layout; raise ``ValueError``."""
    data, layout, want = msg.data, msg.layout, expected.dim[0]
    if len(data) != want.size:
        raise ValueError(f'{what}: {len(data)} elements: expected [{want.label}]')
    dim, offset = layout.dim, layout.data_offset
    if (dim or offset) and (offset or len(dim) != 1 or dim[0].label != want.label
                            or dim[0].size != want.size):
        found = [(d.label, d.size) for d in dim]
        raise ValueError(f'{what}: layout {found} (label, size) is not {[(want.label, want.size)]}'
                         + (f', data_offset {offset}' if offset else ''))
    return data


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


def bits_to_ros(step: int, bits: str) -> UInt32MultiArray:
    """Return the message of a step's bits (an observation, an input or an action)."""
    _check_step_arg(step)
    if not bits or bits.strip('01'):
        raise ValueError(f'bits {bits!r} are not 0/1')
    return _array(UInt32MultiArray, 'I', _bits_layout(len(bits)), (step, *map(int, bits)))


def bits_from_ros(msg: UInt32MultiArray, length: int) -> Tuple[int, str]:
    """Return ``(step, bits)`` of a bit message of ``length`` bits; raise ``ValueError``."""
    data = _data(msg, _bits_layout(length), 'bits')
    values = data.tolist()[1:]
    if max(values, default=0) > 1:
        raise ValueError(f'bits {values} are not 0/1')
    return _step(data[0], 'bits'), ''.join(map(str, values))


def _value_to_ros(step: int, value: float, name: str) -> Float64MultiArray:
    """Return the message ``[step, value]`` of ``name`` (a reward, a payment)."""
    _check_step_arg(step)
    if not math.isfinite(value):
        raise ValueError(f'{name} {value!r} is not finite')
    return _array(Float64MultiArray, 'd', LAYOUTS[name], (step, value))


def _value_from_ros(msg: Float64MultiArray, limit: float = math.inf, *,
                    name: str) -> Tuple[int, float]:
    """Return ``(step, value)``; raise ``ValueError`` if malformed, not finite or > ``limit``."""
    data = _data(msg, LAYOUTS[name], name)
    step, value = _step(data[0], name), float(data[1])
    if not math.isfinite(value) or abs(value) > limit:
        raise ValueError(f'{name} {value!r} refused: not finite or above {limit}')
    return step, value


# The reward (> 0) or punishment (< 0) for a step; what the acting LCS's winner pays LCS-C's.
reward_to_ros = functools.partial(_value_to_ros, name='reward')
reward_from_ros = functools.partial(_value_from_ros, name='reward')
payment_to_ros = functools.partial(_value_to_ros, name='payment')
payment_from_ros = functools.partial(_value_from_ros, name='payment')


def population_to_ros(row: dict) -> Float64MultiArray:
    """Return the message of an ``experiment.population_row`` (its ``lcs`` is the topic's)."""
    values = [row[f] for f in FIELDS['population']]
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
               for v in values):
        raise ValueError(f'population row {row!r:.80} has a value that is not a number')
    return _array(Float64MultiArray, 'd', LAYOUTS['population'], values)


def population_from_ros(msg: Float64MultiArray, lcs: str) -> dict:
    """Return the population row of ``lcs`` in a message; raise ``ValueError`` if malformed."""
    data = list(_data(msg, LAYOUTS['population'], 'population'))
    row: Dict[str, object] = {'lcs': lcs}
    for name, value in zip(FIELDS['population'], data):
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


def step_done_to_ros(step: int) -> UInt32MultiArray:
    """Return the message saying that ``step`` is recorded."""
    return _array(UInt32MultiArray, 'I', LAYOUTS['step_done'], (_check_step_arg(step),))


def step_done_from_ros(msg: UInt32MultiArray) -> int:
    """Return the recorded step; raise ``ValueError`` if malformed."""
    return _step(_data(msg, LAYOUTS['step_done'], 'step_done')[0], 'step_done')


def grant_to_ros(reader: int, allowed: int) -> UInt32MultiArray:
    """Return the message of ``reader`` allowing the world to run up to step ``allowed``."""
    return _array(UInt32MultiArray, 'I', LAYOUTS['grant'], (reader, _check_step_arg(allowed)))


def grant_from_ros(msg: UInt32MultiArray) -> Tuple[int, int]:
    """Return ``(reader, allowed)``; raise ``ValueError`` if malformed."""
    data = _data(msg, LAYOUTS['grant'], 'grant')
    return int(data[0]), _step(data[1], 'grant')


def applied_to_ros(step: int, applied: dict) -> Int32MultiArray:
    """Return the message of what the world applied in ``step`` (``record.applied_fields``)."""
    _check_step_arg(step)
    values = (*applied['applied'], *applied['robot_after'], *applied['light_after'])
    if len(values) != 6 or not all(-MAX_STEP <= v <= MAX_STEP for v in values):
        raise ValueError(f'applied {applied!r:.80} is not a move and two cells')
    return _array(Int32MultiArray, 'i', LAYOUTS['applied'], (step, *values))


def applied_from_ros(msg: Int32MultiArray) -> Tuple[int, dict]:
    """Return ``(step, {'applied', 'robot_after', 'light_after'})``; raise ``ValueError``."""
    step, dx, dy, rx, ry, lx, ly = (int(v) for v in _data(msg, LAYOUTS['applied'], 'applied'))
    if min(rx, ry, lx, ly) < 0:
        raise ValueError(f'applied: cell ({rx}, {ry}) or ({lx}, {ly}) is off the grid')
    return _step(step, 'applied'), {'applied': [dx, dy], 'robot_after': [rx, ry],
                                    'light_after': [lx, ly]}


def episode_to_ros(episode: int, outcome: str, steps: int, end_step: int) -> UInt32MultiArray:
    """Return the message of an ended episode (``outcome`` 'goal' or 'caught')."""
    return _array(UInt32MultiArray, 'I', LAYOUTS['episode'],
                  (episode, OUTCOMES.index(outcome), steps, _check_step_arg(end_step)))


def episode_from_ros(msg: UInt32MultiArray) -> dict:
    """Return ``{'episode', 'outcome', 'steps', 'end_step'}``; raise ``ValueError`` if bad."""
    episode, outcome, steps, end_step = _data(msg, LAYOUTS['episode'], 'episode')
    if outcome >= len(OUTCOMES):
        raise ValueError(f'episode outcome {outcome}: expected 0 goal, 1 caught or 2 stopped')
    end_step = _step(end_step, 'episode')
    if episode > MAX_STEP or steps > end_step + 1 \
            or (steps < 1 and OUTCOMES[outcome] != 'stopped'):
        raise ValueError(f'episode {episode} of {steps} steps ending at step {end_step}: '
                         'out of range')
    return {'episode': int(episode), 'outcome': OUTCOMES[outcome], 'steps': int(steps),
            'end_step': end_step}


def performance_to_ros(step: int, summary: dict) -> Float64MultiArray:
    """Return the labelled numbers of a ``ReinforcementProgram.summary()`` (NaN: none yet)."""
    def number(v):
        return math.nan if v is None else float(v)

    measures = tuple(summary['performance'])
    layout = next((n for n, known in PERFORMANCE_MEASURES.items() if measures == known), None)
    if layout is None:
        raise ValueError(f'measures {list(measures)}: expected {MEASURES} or {FLAT_MEASURES}')
    values = [float(_check_step_arg(step))]
    for name in PERFORMANCE_MEASURES[layout]:
        p = summary['performance'][name]
        values += [number(p['cumulative']), number(p['last_block'])]
    values += [summary['episodes'], summary['caught'], number(summary['catch_rate'])]
    return _array(Float64MultiArray, 'd', LAYOUTS[layout], values)


def performance_from_ros(msg: Float64MultiArray) -> dict:
    """Return ``{'step', <measure>: (all, last50), 'episodes', 'caught', 'catch_rate'}``."""
    data = list(msg.data)
    layout = next((n for n in PERFORMANCE_MEASURES if len(FIELDS[n]) == len(data)), None)
    if layout is None:
        fields = FIELDS['performance']
        raise ValueError(f'{len(data)} elements: expected {len(fields)} ({", ".join(fields)}) '
                         f'or {len(FIELDS["performance_flat"])} (a flat run)')
    _data(msg, LAYOUTS[layout], 'performance')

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
