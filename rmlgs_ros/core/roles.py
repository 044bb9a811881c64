"""The run's vocabulary: the LCS and their shapes, the run's options, routing and moves."""

from __future__ import annotations

import dataclasses
from typing import Optional, Tuple
import zlib

from rmlgs_ros.core.errors import ParameterError, Range
from rmlgs_ros.core.reinforcement import ReinforcementProgram
from rmlgs_ros.core.world import move_of


@dataclasses.dataclass(frozen=True)
class LcsSpec:
    """The shape of one classifier system of the hierarchy."""

    condition_bits: int
    action_bits: int
    cells: int  # cells moved per step; 0 for LCS-C, which routes instead of moving


SPECS = {'lcs_c': LcsSpec(5, 1, 0), 'lcs_1': LcsSpec(4, 4, 1), 'lcs_2': LcsSpec(4, 4, 2)}
LCS_NAMES = tuple(SPECS)  # the hierarchy's LCS
MOVERS = tuple(name for name, spec in SPECS.items() if spec.cells)  # LCS-1, LCS-2
# The flat architecture's one LCS: the cells it moves come from its action's speed bit.
FLAT = 'flat'
FLAT_SPECS = {FLAT: LcsSpec(5, 5, 0)}
ALL_LCS = (*LCS_NAMES, FLAT)  # every LCS of either architecture
ARCHITECTURES = ('hierarchy', 'flat')
SCHEDULES = ('holistic', 'modular')
CREDITS = ('immediate', 'bucket_brigade')
CHOICES = {'architecture': ARCHITECTURES, 'schedule': SCHEDULES, 'credit': CREDITS}
POPULATION_FIELDS = ('lcs', 'cycle', 'step', 'size', 'distinct', 'mean_specificity', 'covered',
                     'offspring', 'offspring_winners', 'removed')


@dataclasses.dataclass(frozen=True)
class Options:
    """The options of a run's instruments (the nodes' read-only ``experiment.*`` parameters)."""

    architecture: str = dataclasses.field(default='hierarchy', metadata={
        'doc': "'hierarchy' (LCS-C, LCS-1, LCS-2) or 'flat' (one LCS: 5 bits -> 4 move flags "
               'and a speed bit)', 'read_only': True})
    schedule: str = dataclasses.field(default='holistic', metadata={
        'doc': "'holistic' (all learn at once) or 'modular' (LCS-1 and LCS-2 learn alone for "
               'pretrain_steps steps, then LCS-C with them frozen)', 'read_only': True})
    credit: str = dataclasses.field(default='immediate', metadata={
        'doc': "'immediate' (the trainer pays every LCS) or 'bucket_brigade' (LCS-1/2 pay their "
               'bid to LCS-C on lcs_c/payment; the trainer pays only the LCS that moved)',
        'read_only': True})
    pretrain_steps: int = dataclasses.field(default=1000, metadata={
        'doc': "steps of LCS-1's and LCS-2's training alone (schedule 'modular')",
        'read_only': True, 'range': Range(1)})
    population_period: int = dataclasses.field(default=100, metadata={
        'doc': 'cycles of an LCS between its population samples (<lcs>/population)',
        'read_only': True, 'range': Range(1)})

    def __post_init__(self):
        """Check the combination; raise ``ParameterError`` naming the parameter."""
        check_options(self.architecture, self.schedule, self.credit, self.pretrain_steps,
                      self.population_period)

    @property
    def lcs_names(self) -> tuple:
        """Return the names of the run's LCS (its nodes)."""
        return tuple(FLAT_SPECS if self.architecture == 'flat' else SPECS)

    @property
    def nodes(self) -> tuple:
        """Return the nodes of the run: the world, the trainer and the LCS of its architecture."""
        return ('world', 'trainer', *self.lcs_names)

    @property
    def movers(self) -> tuple:
        """Return the LCS that move the robot (LCS-1 and LCS-2, or the flat LCS)."""
        return (FLAT,) if self.architecture == 'flat' else MOVERS

    def pretraining(self, step: int) -> bool:
        """Whether ``step`` is in the modular schedule's first phase (LCS-C does not respond)."""
        return self.schedule == 'modular' and step < self.pretrain_steps

    def frozen(self, step: int) -> bool:
        """Whether LCS-1 and LCS-2 are frozen at ``step`` (the modular schedule's second phase)."""
        return self.schedule == 'modular' and step >= self.pretrain_steps


def rewards_of(credit: str, program: ReinforcementProgram, ok_switch: Optional[bool],
               ok_move: bool, payment: float = 0.0) -> Tuple[float, float]:
    """
    Return a hierarchy step's rewards: (LCS-C's, the acting LCS's); see ``Experiment.step``.

    ``ok_switch`` None: LCS-C did not respond. ``payment``: the acting winner's bid (the brigade).
    """
    if credit == 'bucket_brigade':
        return (0.0 if ok_switch is None else payment,
                program.reward_for(ok_switch is not False and ok_move))
    return (0.0 if ok_switch is None else program.reward_for(ok_switch),
            program.reward_for(ok_move))


def move_and_cells(lcs: str, action: str) -> Tuple[Tuple[int, int], int]:
    """Return the unit move and the cells of an acting LCS's action (flat: 4 flags + speed)."""
    if lcs == FLAT:
        return move_of(action[:4]), 2 if action[4] == '1' else 1
    return move_of(action), SPECS[lcs].cells


def route(decision: str) -> str:
    """Return the LCS that LCS-C's decision sends the direction bits to."""
    return 'lcs_2' if decision == '1' else 'lcs_1'


def stream_seed(seed: int, name: str) -> list:
    """Return the seed of one component's random stream, derived from the run's seed."""
    return [int(seed), zlib.crc32(name.encode())]


def check_options(architecture: str, schedule: str, credit: str, pretrain_steps: int = 1000,
                  population_period: int = 100) -> None:
    """Raise ``ParameterError`` naming the option when a combination is invalid or meaningless."""
    values = {'architecture': architecture, 'schedule': schedule, 'credit': credit}
    for name, allowed in CHOICES.items():
        value = values[name]
        if value not in allowed:
            raise ParameterError(name, f'{name} {value!r}: expected one of {", ".join(allowed)}')
    for name, value in (('pretrain_steps', pretrain_steps),
                        ('population_period', population_period)):
        bounds = Options.__dataclass_fields__[name].metadata['range']
        if not isinstance(value, int) or isinstance(value, bool) or not bounds.holds(value):
            raise ParameterError(name, f'{name} {value!r}: expected an integer in {bounds}')
    if architecture == 'flat' and (schedule, credit) != ('holistic', 'immediate'):
        raise ParameterError('architecture', 'the flat architecture has one LCS: only schedule '
                             'holistic and credit immediate apply to it')
    if schedule == 'modular' and credit == 'bucket_brigade':
        raise ParameterError('schedule', 'schedule modular with credit bucket_brigade: LCS-C '
                             'would learn only from the bids of frozen LCSs, which do not depend '
                             'on its choice')
