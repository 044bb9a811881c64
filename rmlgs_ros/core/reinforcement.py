"""
The reinforcement program (the trainer) and the performance measure of RMLGS (section 5).

LCS-C's response is correct exactly when it chose LCS-2 (action ``1``) under emergency and LCS-1
(action ``0``) otherwise. LCS-1's and LCS-2's response is correct exactly when its move is the
sensed direction of the light (the detectors' 4 flags; under the Chebyshev distance several moves
often bring the robot as near, but only this one is correct). Correct earns the reward, wrong the
punishment. ``P = correct / all responses``, for each LCS on its own, from the
start and per block of ``block`` (50) responses; the system's step is correct when every LCS that
responded in it was.

The flat architecture (one classifier system, 5 bits -> 5 bits: the 4 move flags, then a speed
bit, ``1`` = two cells) is judged by ``flat_correct``: the move is the sensed direction and the
speed is two cells exactly under emergency. Its measures are ``FLAT_MEASURES``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Optional

from rmlgs_ros.core.errors import check_ranges, ParameterError, Range
from rmlgs_ros.core.world import move_of

MEASURES = ('lcs_c', 'lcs_1', 'lcs_2', 'system')
FLAT_MEASURES = ('flat', 'system')


def switch_correct(observation: str, decision: str) -> bool:
    """LCS-C: choose LCS-2 (``1``) exactly under emergency (the observation's first bit)."""
    return decision == observation[0]


def move_correct(direction: str, action: str) -> bool:
    """LCS-1 / LCS-2: the move equals the light's sensed direction (``direction``, 4 flags)."""
    return move_of(action) == move_of(direction)


def flat_correct(observation: str, action: str) -> bool:
    """
    Judge the flat LCS: ``action`` = 4 move flags + a speed bit (``1``: two cells, ``0``: one).

    Correct exactly when the move is the light's sensed direction (the observation's last 4
    bits) and the speed bit equals the emergency bit (two cells exactly under emergency).
    """
    return move_correct(observation[1:], action[:4]) and switch_correct(observation, action[4])


def judge(lcs: str, observation: str, action: str) -> bool:
    """Whether ``lcs``'s ``action`` is right for the world's 5-bit ``observation`` (the rule)."""
    if lcs == 'flat':
        return flat_correct(observation, action)
    if lcs == 'lcs_c':
        return switch_correct(observation, action)
    return move_correct(observation[1:], action)


class Performance:
    """Proportion correct from the start and over the last completed block of responses."""

    def __init__(self, block: int = 50):
        self.block = block
        self.total = 0
        self.correct = 0
        self.last_block: Optional[float] = None
        self._block_correct = 0

    def add(self, ok: bool) -> None:
        """Count one response."""
        self.total += 1
        self.correct += bool(ok)
        self._block_correct += bool(ok)
        if self.total % self.block == 0:
            self.last_block = self._block_correct / self.block
            self._block_correct = 0

    @property
    def cumulative(self) -> Optional[float]:
        """Return correct / all responses so far (None before the first)."""
        return self.correct / self.total if self.total else None

    def as_dict(self) -> dict:
        """Return the measure as plain data."""
        return {'responses': self.total, 'correct': self.correct,
                'cumulative': self.cumulative, 'last_block': self.last_block}


@dataclasses.dataclass(frozen=True)
class TrainerConfig:
    """The reinforcement program's parameters."""

    reward: float = dataclasses.field(default=3.0, metadata={
        'doc': 'reinforcement of a correct response (> 0)', 'range': Range(0, open_lo=True)})
    punishment: float = dataclasses.field(default=-20.0, metadata={
        'doc': 'reinforcement of a wrong response (< 0)', 'range': Range(None, 0, open_hi=True)})
    block: int = dataclasses.field(default=50, metadata={
        'doc': 'responses per block of the last-block performance', 'read_only': True,
        'range': Range(1)})

    def __post_init__(self):
        """Check the values; raise ``ValueError`` naming the bad one."""
        def number(v):
            return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

        for name, ok in (('reward', number(self.reward)), ('punishment', number(self.punishment)),
                         ('block', number(self.block) and isinstance(self.block, int))):
            if not ok:
                raise ParameterError(name, f'value {getattr(self, name)!r} is invalid')
        check_ranges(self)


class ReinforcementProgram:
    """Judges responses, keeps the performance measures and the episode counts."""

    def __init__(self, config: TrainerConfig = TrainerConfig(), measures=MEASURES):
        self.config = config
        self.performance = {name: Performance(config.block) for name in measures}
        self.episodes = 0
        self.caught = 0

    def reward_for(self, ok: bool) -> float:
        """Return the reinforcement for a correct or wrong response."""
        return self.config.reward if ok else self.config.punishment

    def score(self, ok_switch: Optional[bool], lcs: str, ok_move: bool) -> None:
        """
        Count one step: LCS-C's response and the response of ``lcs`` (lcs_1 or lcs_2).

        ``ok_switch`` None: LCS-C did not respond in this step (the modular schedule's first
        phase); the system's step is then judged by the one response there was.
        """
        if ok_switch is not None:
            self.performance['lcs_c'].add(ok_switch)
        self.performance[lcs].add(ok_move)
        self.performance['system'].add(ok_switch is not False and ok_move)

    def score_flat(self, ok: bool) -> None:
        """Count one step of the flat architecture (its one LCS is the whole system)."""
        self.performance['flat'].add(ok)
        self.performance['system'].add(ok)

    def episode_end(self, outcome: str) -> None:
        """Count an ended episode (``'caught'`` or ``'goal'``)."""
        self.episodes += 1
        self.caught += outcome == 'caught'

    def snapshot(self) -> dict:
        """Return the counters as plain data (to go on after a restart)."""
        return {'episodes': self.episodes, 'caught': self.caught,
                'performance': {k: [p.total, p.correct, p.last_block, p._block_correct]
                                for k, p in self.performance.items()}}

    def restore(self, snapshot: dict) -> None:
        """Go on from a ``snapshot()``; raise ``ValueError`` (changing nothing) if it is bad."""
        try:
            episodes, caught = int(snapshot['episodes']), int(snapshot['caught'])
            values = {k: [int(v[0]), int(v[1]), None if v[2] is None else float(v[2]),
                          int(v[3])] for k, v in snapshot['performance'].items()}
            if set(values) != set(self.performance):
                raise ValueError(f'measures {sorted(values)}')
        except (KeyError, TypeError, ValueError, IndexError) as e:
            raise ValueError(f'invalid trainer snapshot: {e}') from None
        self.episodes, self.caught = episodes, caught
        for k, (total, correct, last_block, block_correct) in values.items():
            p = self.performance[k]
            p.total, p.correct, p.last_block, p._block_correct = (total, correct, last_block,
                                                                  block_correct)

    @property
    def catch_rate(self) -> Optional[float]:
        """Return the proportion of ended episodes in which the light was caught."""
        return self.caught / self.episodes if self.episodes else None

    def summary(self) -> dict:
        """Return every measure as plain data."""
        return {'performance': {k: p.as_dict() for k, p in self.performance.items()},
                'episodes': self.episodes, 'caught': self.caught, 'catch_rate': self.catch_rate}


def performance_line(step: int, summary: dict) -> str:
    """Return the labelled line of ``/performance`` for people (nothing parses it)."""
    def fmt(value: Optional[float]) -> str:
        return '-' if value is None else f'{value:.3f}'

    parts = [f'step={step}']
    for name in summary['performance']:
        p = summary['performance'][name]
        parts.append(f'{name}: all={fmt(p["cumulative"])} last50={fmt(p["last_block"])}')
    parts.append(f'episodes={summary["episodes"]} caught={summary["caught"]} '
                 f'catch_rate={fmt(summary["catch_rate"])}')
    return ' | '.join(parts)
