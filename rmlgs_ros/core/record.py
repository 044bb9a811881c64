"""
The record of one step: its fields, defined once, how it is made and how it is checked.

The trainer makes it (``make_record``), the supervisor's monitor checks every one it receives
(``check_record``) before the report writer writes it, and the pure core's ``Experiment`` makes
the same records, so tests compare them field for field.
"""

from __future__ import annotations

import math
from typing import Optional

from rmlgs_ros.core.reinforcement import judge
from rmlgs_ros.core.world import active_robot, sense

MAX_STEP = 2 ** 31 - 1
FIELDS = ('step', 'goal', 'light', 'robots', 'active', 'observation', 'lcs_c_action', 'lcs',
          'action', 'lcs_c_reward', 'lcs_reward', 'lcs_c_correct', 'lcs_correct')


def make_record(step: int, state: dict, observation: str, decision: str, lcs: str, action: str,
                rewards, correct) -> dict:
    """Return the record of a step: positions, messages, decisions, actions, rewards, verdicts."""
    return {'step': step,
            'goal': list(state['goal']), 'light': list(state['light']),
            'robots': [list(r) for r in state['robots']], 'active': state['active'],
            'observation': observation, 'lcs_c_action': decision, 'lcs': lcs, 'action': action,
            'lcs_c_reward': rewards[0], 'lcs_reward': rewards[1],
            'lcs_c_correct': correct[0], 'lcs_correct': correct[1]}


def _cell(value, what: str) -> tuple:
    if not (isinstance(value, list) and len(value) == 2
            and all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= MAX_STEP
                    for v in value)):
        raise ValueError(f'{what} {value!r:.40} is not a cell')
    return tuple(value)


def _bits(value, length: int, what: str) -> str:
    if not (isinstance(value, str) and len(value) == length and not value.strip('01')):
        raise ValueError(f'{what} {value!r:.40} is not {length} bits')
    return value


def check_record(record, previous: Optional[dict] = None) -> dict:
    """
    Return ``record`` if it is a whole, self-consistent step record; raise ``ValueError``.

    Checked: exactly the fields of ``FIELDS``, their types and ranges; the active robot and the
    observation agree with the positions; the LCS is the one LCS-C's decision routes to; both
    verdicts follow the judging rule, and the rewards their sign. With ``previous`` (the record
    before it): the next step, the same goal and the same number of robots.
    """
    from rmlgs_ros.core.hierarchy import route  # the hierarchy imports this module
    if not isinstance(record, dict) or set(record) != set(FIELDS):
        got = sorted(record) if isinstance(record, dict) else type(record).__name__
        raise ValueError(f'record fields {got}: expected {list(FIELDS)}')
    step = record['step']
    if not (isinstance(step, int) and not isinstance(step, bool) and 0 <= step <= MAX_STEP):
        raise ValueError(f'record step {step!r:.40} is out of range')
    goal, light = _cell(record['goal'], 'goal'), _cell(record['light'], 'light')
    robots = record['robots']
    if not (isinstance(robots, list) and 1 <= len(robots) <= 3):
        raise ValueError(f'record robots {robots!r:.60} is not 1 to 3 cells')
    robots = [_cell(r, 'robot') for r in robots]
    observation = _bits(record['observation'], 5, 'observation')
    decision = _bits(record['lcs_c_action'], 1, 'lcs_c_action')
    action = _bits(record['action'], 4, 'action')
    if record['active'] != active_robot(robots, light) or isinstance(record['active'], bool):
        raise ValueError(f'record active {record["active"]!r:.20} is not the robot nearest the '
                         'light')
    if observation[1:] != sense(robots[record['active']], light):
        raise ValueError(f"observation {observation} is not the light's direction")
    if record['lcs'] != route(decision):
        raise ValueError(f'lcs {record["lcs"]!r:.20} is not the route of {decision}')
    for name, lcs, bits in (('lcs_c', 'lcs_c', decision), ('lcs', record['lcs'], action)):
        ok, reward = record[f'{name}_correct'], record[f'{name}_reward']
        if not isinstance(ok, bool) or ok != judge(lcs, observation, bits):
            raise ValueError(f'{name}_correct {ok!r:.20} is not the verdict')
        if not (isinstance(reward, (int, float)) and not isinstance(reward, bool)
                and math.isfinite(reward) and (reward > 0) == ok and reward != 0):
            raise ValueError(f'{name}_reward {reward!r:.20} does not match the verdict')
    if previous is not None:
        if step != previous['step'] + 1:
            raise ValueError(f'record step {step} does not follow step {previous["step"]}')
        if list(goal) != previous['goal'] or len(robots) != len(previous['robots']):
            raise ValueError(f'record of step {step}: another goal or number of robots')
    return record
