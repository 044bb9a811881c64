"""
The record of one step: its fields, defined once, how it is made and how it is checked.

The trainer and the pure core's ``Experiment`` make it (``make_record``), the monitor checks it
(``check_record``). Beside the LCS's action it carries what the world applied
(``APPLIED_FIELDS``): ``disagreements`` names where the parts do not agree.
"""

from __future__ import annotations

import math
from typing import Optional

from rmlgs_ros.core.reinforcement import flat_correct, judge, switch_correct
from rmlgs_ros.core.roles import FLAT, move_and_cells, Options, route
from rmlgs_ros.core.world import active_robot, episode_outcome, sense

MAX_STEP = 2 ** 31 - 1
APPLIED_FIELDS = ('applied', 'robot_after', 'light_after')  # from the world: what it applied
FIELDS = ('step', 'goal', 'light', 'robots', 'active', 'observation', 'lcs_c_action', 'lcs',
          'action', *APPLIED_FIELDS, 'lcs_c_reward', 'lcs_reward', 'lcs_c_correct',
          'lcs_correct')


def applied_fields(move, cells: int, robot, light) -> dict:
    """Return what the world applied: the move in cells, where the robot and the light ended."""
    return {'applied': [int(move[0]) * cells, int(move[1]) * cells], 'robot_after': list(robot),
            'light_after': list(light)}


def make_record(step: int, state: dict, observation: str, decision: str, lcs: str, action: str,
                rewards, correct, applied: dict) -> dict:
    """Return the record of a step (``applied``: what the world applied, ``applied_fields``)."""
    return {'step': step,
            'goal': list(state['goal']), 'light': list(state['light']),
            'robots': [list(r) for r in state['robots']], 'active': state['active'],
            'observation': observation, 'lcs_c_action': decision, 'lcs': lcs, 'action': action,
            **{k: list(applied[k]) for k in APPLIED_FIELDS},
            'lcs_c_reward': rewards[0], 'lcs_reward': rewards[1],
            'lcs_c_correct': correct[0], 'lcs_correct': correct[1]}


def flat_record(step: int, state: dict, observation: str, action: str, reward: float,
                applied: dict) -> dict:
    """Return the record of a flat step: ``lcs_c_action`` is the speed bit (see the README)."""
    return make_record(step, state, observation, action[4], FLAT, action, (0.0, reward),
                       (switch_correct(observation, action[4]), flat_correct(observation, action)),
                       applied)


def check_applied(robot, light, applied: dict) -> dict:
    """
    Return ``applied`` if it can be what the world did from these positions; raise ValueError.

    A grid move of c cells; the robot went at most c cells its way on each axis (the edge and the
    light's cell stop it), none on the other; the light ended at most a cell from where it was.
    """
    move = applied.get('applied') if isinstance(applied, dict) else None
    if not (isinstance(move, list) and len(move) == 2 and all(_count(v, -MAX_STEP) for v in move)):
        raise ValueError(f'applied {move!r:.40} is not a move [dx, dy]')
    cells = max(abs(move[0]), abs(move[1]))
    if any(v and abs(v) != cells for v in move):
        raise ValueError(f'applied {move} is not a grid move')
    after = _cell(applied.get('robot_after'), 'robot_after')
    light_after = _cell(applied.get('light_after'), 'light_after')
    if not all(0 <= (a - r) * (v > 0) - (a - r) * (v < 0) <= cells and (v or a == r)
               for a, r, v in zip(after, robot, move)):
        raise ValueError(f'robot_after {list(after)} is not on the move {move} from '
                         f'{list(robot)}')
    if max(abs(light_after[0] - light[0]), abs(light_after[1] - light[1])) > 1:
        raise ValueError(f'light_after {list(light_after)} is more than a cell from '
                         f'{list(light)}')
    return applied


def robots_after(record: dict) -> list:
    """Return every robot's cell after the step (only the active one moves)."""
    robots = [list(r) for r in record['robots']]
    robots[record['active']] = list(record['robot_after'])
    return robots


def outcome_of(record: dict) -> Optional[str]:
    """Return how a checked record's step ended its episode ('caught', 'goal'), or None."""
    return episode_outcome(record['light_after'], robots_after(record), record['goal'])


class Episodes:
    """The episodes that a run's records end, in order (exact whatever the world's messages)."""

    def __init__(self):
        self.ended = 0   # episodes ended so far
        self._first = 0  # the step the current one began with

    def note(self, record: dict) -> Optional[dict]:
        """Take the next checked record; return the episode it ended (a row of episodes.csv)."""
        outcome = outcome_of(record)
        if outcome is None:
            return None
        step = record['step']
        episode = {'episode': self.ended, 'outcome': outcome, 'steps': step + 1 - self._first,
                   'end_step': step}
        self.ended, self._first = self.ended + 1, step + 1
        return episode


class WorldSteps:
    """
    The world's own messages of each step, as heard: a record must be made of them.

    A record of a step is the world's when its observation, positions and applied move are
    among the ``observation``, ``state`` and ``applied`` messages heard for that step (at most
    ``CANDIDATES`` of each kind, a new one replacing the oldest), so a record forged for a step
    the world has not made yet is found out. Only steps within ``keep`` of the latest heard are
    kept (one far ahead is no world's).
    """

    CANDIDATES = 4
    KINDS = ('observation', 'state', 'applied')

    def __init__(self, keep: int = 1000):
        self.keep = keep
        self.steps = {}  # step -> {kind: [values]}
        self.last = -1   # the latest step heard

    def add(self, step: int, kind: str, value) -> None:
        """Keep a message of the world (``kind`` one of ``KINDS``) for ``step``."""
        if abs(step - self.last) > self.keep:
            return  # long gone, or too far ahead to be the world's
        values = self.steps.setdefault(step, {k: [] for k in self.KINDS})[kind]
        if value not in values:
            values.append(value)
            del values[:-self.CANDIDATES]
        self.last = max(self.last, step)
        if len(self.steps) > 2 * self.keep:
            for old in [s for s in self.steps if s < self.last - self.keep]:
                del self.steps[old]

    def verdict(self, record: dict) -> Optional[str]:
        """
        Return '' if ``record`` is made of its step's messages, else what is not; None: not yet.

        Not yet: a kind of the step's messages is not heard yet, and none of a later step (they
        would mean that the world went on: this step's were lost here, and cannot be checked).
        """
        step = record['step']
        heard = self.steps.get(step, {k: [] for k in self.KINDS})
        if not all(heard.values()):
            return None if self.last <= step else ''
        state = {'goal': record['goal'], 'light': record['light'], 'robots': record['robots']}
        applied = {k: record[k] for k in APPLIED_FIELDS}
        for kind, value in (('observation', record['observation']), ('state', state),
                            ('applied', applied)):
            if value not in heard[kind]:
                return f'its {kind} is not one the world sent for step {step}'
        return ''


def disagreements(record: dict, previous: Optional[dict] = None) -> list:
    """
    Return what in a checked record does not agree (empty: all of it does).

    The applied move against the action's, and with ``previous`` the positions against where it
    left them (unless it ended an episode).
    """
    found = []
    move, cells = move_and_cells(record['lcs'], record['action'])
    meant = [move[0] * cells, move[1] * cells]
    if record['applied'] != meant:
        found.append(f'step {record["step"]}: the world applied {record["applied"]}, '
                     f'{record["lcs"]} action {record["action"]} is {meant}')
    if previous is not None:
        light, robots = previous['light_after'], robots_after(previous)
        moved = record['light'] != light or record['robots'] != robots
        if moved and outcome_of(previous) is None:
            found.append(f'step {record["step"]}: light {record["light"]}, robots '
                         f'{record["robots"]} are not where step {previous["step"]} left them '
                         f'({light}, {robots})')
    return found


def _count(value, low: int = 0) -> bool:
    """Whether ``value`` is an integer (not a bool) from ``low`` to ``MAX_STEP``."""
    return isinstance(value, int) and not isinstance(value, bool) and low <= value <= MAX_STEP


def _cell(value, what: str) -> tuple:
    if not (isinstance(value, list) and len(value) == 2 and all(map(_count, value))):
        raise ValueError(f'{what} {value!r:.40} is not a cell')
    return tuple(value)


def _bits(value, length: int, what: str) -> str:
    if not (isinstance(value, str) and len(value) == length and not value.strip('01')):
        raise ValueError(f'{what} {value!r:.40} is not {length} bits')
    return value


def _reward(value, name: str, ok: Optional[bool]) -> None:
    """Check a reward: finite, and when ``ok`` is a verdict, its sign (None: any finite value)."""
    if not (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value) and (ok is None or ((value > 0) == ok and value != 0))):
        raise ValueError(f'{name}_reward {value!r:.20} does not match the verdict')


def _check_verdicts(record: dict, options, silent: bool, observation: str, decision: str,
                    action: str, expected: str) -> None:
    """Check both verdicts against the judging rule, and the rewards against them."""
    flat = options.architecture == 'flat'
    verdicts = {'lcs_c': True if silent else judge('lcs_c', observation, decision),
                'lcs': judge(expected, observation, action)}
    for name, ok in verdicts.items():
        if not isinstance(record[f'{name}_correct'], bool) or record[f'{name}_correct'] != ok:
            raise ValueError(f'{name}_correct {record[f"{name}_correct"]!r:.20} is not the '
                             'verdict')
    if flat or silent:
        if record['lcs_c_reward'] != 0.0 or isinstance(record['lcs_c_reward'], bool):
            raise ValueError(f'lcs_c_reward {record["lcs_c_reward"]!r:.20} is not 0')
        _reward(record['lcs_reward'], 'lcs', verdicts['lcs'])
    elif options.credit == 'bucket_brigade':
        _reward(record['lcs_c_reward'], 'lcs_c', None)
        _reward(record['lcs_reward'], 'lcs', verdicts['lcs_c'] and verdicts['lcs'])
    else:
        _reward(record['lcs_c_reward'], 'lcs_c', verdicts['lcs_c'])
        _reward(record['lcs_reward'], 'lcs', verdicts['lcs'])


def check_record(record, previous: Optional[dict] = None, options=None) -> dict:
    """
    Return ``record`` if it is a whole, self-consistent step record; raise ``ValueError``.

    Checked: the fields, their types and ranges; the active robot, the observation and the applied
    move against the positions; the LCS against LCS-C's route; the verdicts against the judging
    rule and the rewards against them; with ``previous``, the next step, the same goal and robots.
    ``options`` (default the paper's run) says what a run's records are (flat, modular, bucket
    brigade).
    """
    options = options or Options()
    if not isinstance(record, dict) or set(record) != set(FIELDS):
        got = sorted(record) if isinstance(record, dict) else type(record).__name__
        raise ValueError(f'record fields {got}: expected {list(FIELDS)}')
    step = record['step']
    if not _count(step):
        raise ValueError(f'record step {step!r:.40} is out of range')
    goal, light = _cell(record['goal'], 'goal'), _cell(record['light'], 'light')
    robots = record['robots']
    if not (isinstance(robots, list) and 1 <= len(robots) <= 3):
        raise ValueError(f'record robots {robots!r:.60} is not 1 to 3 cells')
    robots = [_cell(r, 'robot') for r in robots]
    observation = _bits(record['observation'], 5, 'observation')
    flat = options.architecture == 'flat'
    silent = options.pretraining(step)  # LCS-C did not respond
    decision = '' if silent and record['lcs_c_action'] == '' else \
        _bits(record['lcs_c_action'], 1, 'lcs_c_action')
    action = _bits(record['action'], 5 if flat else 4, 'action')
    if record['active'] != active_robot(robots, light) or isinstance(record['active'], bool):
        raise ValueError(f'record active {record["active"]!r:.20} is not the robot nearest the '
                         'light')
    if observation[1:] != sense(robots[record['active']], light):
        raise ValueError(f"observation {observation} is not the light's direction")
    check_applied(robots[record['active']], light, record)
    expected = FLAT if flat else route(observation[0] if silent else decision)
    if record['lcs'] != expected or (flat and decision != action[4]):
        raise ValueError(f'lcs {record["lcs"]!r:.20} is not the route of {decision}')
    _check_verdicts(record, options, silent, observation, decision, action, expected)
    if previous is not None:
        if step != previous['step'] + 1:
            raise ValueError(f'record step {step} does not follow step {previous["step"]}')
        if list(goal) != previous['goal'] or len(robots) != len(previous['robots']):
            raise ValueError(f'record of step {step}: another goal or number of robots')
    return record
