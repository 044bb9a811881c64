"""
The reinforcement program (the trainer) and the performance measure of RMLGS (section 5).

LCS-C's response is correct exactly when it chose LCS-2 (action ``1``) under emergency and LCS-1
(action ``0``) otherwise. LCS-1's and LCS-2's response is correct exactly when its move is the
light's sensed direction, the move that most reduces the distance to the light. Correct earns the
reward, wrong the punishment. ``P = correct / all responses``, for each LCS on its own, from the
start and per block of ``block`` (50) responses; the system's step is correct when every LCS that
responded in it was.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Optional

from rmlgs_ros.core.world import move_of

MEASURES = ('lcs_c', 'lcs_1', 'lcs_2', 'system')


def switch_correct(observation: str, decision: str) -> bool:
    """LCS-C: choose LCS-2 (``1``) exactly under emergency (the observation's first bit)."""
    return decision == observation[0]


def move_correct(direction: str, action: str) -> bool:
    """LCS-1 / LCS-2: the move equals the light's sensed direction (``direction``, 4 flags)."""
    return move_of(action) == move_of(direction)


def judge(lcs: str, observation: str, action: str) -> bool:
    """Whether ``lcs``'s ``action`` is right for the world's 5-bit ``observation`` (the rule)."""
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

    reward: float = 3.0
    punishment: float = -20.0
    block: int = 50

    def __post_init__(self):
        """Check the values; raise ``ValueError`` naming the bad one."""
        def number(v):
            return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

        for name, ok in (('reward', number(self.reward) and self.reward > 0),
                         ('punishment', number(self.punishment) and self.punishment < 0),
                         ('block', isinstance(self.block, int) and not isinstance(self.block, bool)
                          and self.block >= 1)):
            if not ok:
                raise ValueError(f'parameter {name}: value {getattr(self, name)!r} is invalid')


class ReinforcementProgram:
    """Judges responses, keeps the performance measures and the episode counts."""

    def __init__(self, config: TrainerConfig = TrainerConfig()):
        self.config = config
        self.performance = {name: Performance(config.block) for name in MEASURES}
        self.episodes = 0
        self.caught = 0

    def reward_for(self, ok: bool) -> float:
        """Return the reinforcement for a correct or wrong response."""
        return self.config.reward if ok else self.config.punishment

    def score(self, ok_switch: bool, lcs: str, ok_move: bool) -> None:
        """Count one step: LCS-C's response and the response of ``lcs`` (lcs_1 or lcs_2)."""
        self.performance['lcs_c'].add(ok_switch)
        self.performance[lcs].add(ok_move)
        self.performance['system'].add(ok_switch and ok_move)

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
            if set(values) != set(MEASURES):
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
