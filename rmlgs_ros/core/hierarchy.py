"""
The two-level hierarchy of RMLGS (section 4), and the whole experiment as one pure loop.

LCS-C reads the 5-bit environmental message and answers 1 bit: ``0`` sends the 4 direction bits
to LCS-1 (chase: one cell toward the light), ``1`` to LCS-2 (approach: two cells, under
emergency). LCS-1 and LCS-2 answer a 4-flag move. The ROS 2 nodes run exactly these steps, one
node each; ``Experiment`` runs them in one loop with no ROS at all (the reference the distributed
run is checked against, and the pure-core benchmark).

``Experiment`` also runs the instruments of the paper's claims (the nodes run them too, with the
same ``Options``: the ``experiment.*`` parameters):

- ``architecture='flat'``: one classifier system ``flat`` reads the 5-bit message and answers
  5 bits, the 4 move flags and a speed bit (``1``: two cells, ``0``: one), judged by
  ``reinforcement.flat_correct``; same engine, parameters, world streams and rewards.
- ``schedule='modular'`` (Dorigo and Colombetti's shaping): for the first ``pretrain_steps``
  steps LCS-C does not respond, the message goes to the right LCS (LCS-2 exactly under
  emergency) and LCS-1 and LCS-2 learn; from then on they are frozen (learning and covering off:
  their stores never change) and LCS-C learns with them.
- ``credit='bucket_brigade'``: see ``Experiment.step``.
- Every ``population_period`` cycles of each LCS, a row of its population (``population_row``)
  is appended to ``Experiment.population``.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Dict, Optional, Tuple
import zlib

from rmlgs_ros.core.classifier import ClassifierSystem, Params
from rmlgs_ros.core.record import applied_fields, make_record
from rmlgs_ros.core.reinforcement import (flat_correct, FLAT_MEASURES, MEASURES, move_correct,
                                          ReinforcementProgram, switch_correct, TrainerConfig)
from rmlgs_ros.core.world import move_of, World, WorldConfig


@dataclasses.dataclass(frozen=True)
class LcsSpec:
    """The shape of one classifier system of the hierarchy."""

    condition_bits: int
    action_bits: int
    cells: int  # cells moved per step; 0 for LCS-C, which routes instead of moving


SPECS = {'lcs_c': LcsSpec(5, 1, 0), 'lcs_1': LcsSpec(4, 4, 1), 'lcs_2': LcsSpec(4, 4, 2)}
MOVERS = tuple(name for name, spec in SPECS.items() if spec.cells)  # LCS-1, LCS-2
# The flat architecture's one LCS: the cells it moves come from its action's speed bit.
FLAT = 'flat'
FLAT_SPECS = {FLAT: LcsSpec(5, 5, 0)}
ARCHITECTURES = ('hierarchy', 'flat')
SCHEDULES = ('holistic', 'modular')
CREDITS = ('immediate', 'bucket_brigade')
POPULATION_FIELDS = ('lcs', 'cycle', 'step', 'size', 'distinct', 'mean_specificity', 'covered',
                     'offspring', 'offspring_winners', 'removed')


@dataclasses.dataclass(frozen=True)
class Options:
    """
    The options of a run's instruments (the nodes' ``experiment.*`` parameters, all read-only).

    The same values as ``Experiment``'s keywords; ``check_options`` checks them when built.
    """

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
        'read_only': True})
    population_period: int = dataclasses.field(default=100, metadata={
        'doc': 'cycles of an LCS between its population samples (<lcs>/population)',
        'read_only': True})

    def __post_init__(self):
        """Check the combination; raise ``ValueError`` naming the parameter."""
        try:
            check_options(self.architecture, self.schedule, self.credit, self.pretrain_steps,
                          self.population_period)
        except ValueError as e:
            text = str(e)
            name = next((f.name for f in dataclasses.fields(self) if text.startswith(f.name)),
                        'architecture' if 'flat' in text else 'credit')
            raise ValueError(f'parameter {name}: {text}') from None

    @property
    def lcs_names(self) -> tuple:
        """Return the names of the run's LCS (its nodes)."""
        return tuple(FLAT_SPECS if self.architecture == 'flat' else SPECS)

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

    ``ok_switch`` None: LCS-C did not respond (its reward is 0). ``payment``: the bid the acting
    LCS's winner paid to LCS-C's (the bucket brigade).
    """
    if credit == 'bucket_brigade':
        return (0.0 if ok_switch is None else payment,
                program.reward_for(ok_switch is not False and ok_move))
    return (0.0 if ok_switch is None else program.reward_for(ok_switch),
            program.reward_for(ok_move))


def flat_record(step: int, state: dict, observation: str, action: str, reward: float,
                applied: dict) -> dict:
    """Return the record of a flat step: ``lcs_c_action`` is the speed bit (see the README)."""
    return make_record(step, state, observation, action[4], FLAT, action, (0.0, reward),
                       (switch_correct(observation, action[4]), flat_correct(observation, action)),
                       applied)


def payment_of(system: ClassifierSystem) -> float:
    """Return what an acting LCS's winner pays to LCS-C's (its bid; 0 when none won)."""
    return system.last_bid if system.pending else 0.0


def move_and_cells(lcs: str, action: str) -> Tuple[Tuple[int, int], int]:
    """Return the unit move and the cells of an acting LCS's action (flat: 4 flags + speed)."""
    if lcs == FLAT:
        return move_of(action[:4]), 2 if action[4] == '1' else 1
    return move_of(action), SPECS[lcs].cells


def population_row(name: str, system: ClassifierSystem, step: int,
                   offspring_winners: int = 0) -> dict:
    """
    Return one sample of an LCS's population.

    ``size`` rules in the store, ``distinct`` different (condition, action) pairs among them,
    ``mean_specificity`` the mean fraction of non-``#`` condition positions, and the engine's
    counters so far (cumulative): ``covered`` rules made by covering, ``offspring`` GA children
    added, ``removed`` rules removed (punished below the floor, replaced or weak at a GA run);
    ``offspring_winners`` (cumulative, counted by ``Responder``) the cycles whose winner was a
    GA child.
    """
    rules = system.rules()
    spec = sum(r.specificity for r in rules) / (len(rules) * system.condition_bits) \
        if rules else 0.0
    c = system.counters
    return {'lcs': name, 'cycle': c['cycles'], 'step': step, 'size': len(rules),
            'distinct': len({(r.condition, r.action) for r in rules}),
            'mean_specificity': round(spec, 6), 'covered': c['covered'],
            'offspring': c['offspring'], 'offspring_winners': offspring_winners,
            'removed': c['removed']}


def route(decision: str) -> str:
    """Return the LCS that LCS-C's decision sends the direction bits to."""
    return 'lcs_2' if decision == '1' else 'lcs_1'


def stream_seed(seed: int, name: str) -> list:
    """Return the seed of one component's random stream, derived from the run's seed."""
    return [int(seed), zlib.crc32(name.encode())]


class Responder:
    """An LCS as the hierarchy uses it: it always answers, and a stray reward is refused."""

    def __init__(self, system: ClassifierSystem):
        self.system = system
        self.offspring_winners = 0  # cycles whose winner was made by the GA

    def respond(self, message: str) -> str:
        """Return the winner's action, or all zeros when no rule matched (covering off)."""
        action = self.system.act(message)
        self.offspring_winners += self.system.winner_is_offspring
        return action or '0' * self.system.action_bits

    def reward(self, reward: float) -> bool:
        """Pay ``reward`` to the last winner; return False when nothing was waiting for it."""
        if not self.system.pending:
            return False
        self.system.reinforce(reward)
        return True


class Experiment:
    """World, LCS-C, LCS-1, LCS-2 and the trainer in one loop (what the nodes do, minus ROS)."""

    def __init__(self, world: WorldConfig = WorldConfig(),
                 trainer: TrainerConfig = TrainerConfig(),
                 params: Optional[Dict[str, Params]] = None, seed: int = 0,
                 architecture: str = 'hierarchy', schedule: str = 'holistic',
                 credit: str = 'immediate', pretrain_steps: int = 1000,
                 population_period: int = 100):
        check_options(architecture, schedule, credit, pretrain_steps, population_period)
        params = params or {}
        self.architecture, self.schedule, self.credit = architecture, schedule, credit
        self.pretrain_steps = pretrain_steps if schedule == 'modular' else 0
        self.population_period = population_period
        self.population: list = []
        self._sampled: Dict[str, int] = {}
        self.world = World(world, stream_seed(seed, 'world'))
        flat = architecture == 'flat'
        self.program = ReinforcementProgram(trainer, FLAT_MEASURES if flat else MEASURES)
        self.specs = FLAT_SPECS if flat else SPECS
        self.lcs = {name: Responder(ClassifierSystem(spec.condition_bits, spec.action_bits,
                                                     params.get(name, Params()),
                                                     stream_seed(seed, name)))
                    for name, spec in self.specs.items()}

    def freeze(self, names=('lcs_1', 'lcs_2')) -> None:
        """Turn learning and covering off for ``names``: from now on their stores never change."""
        for name in names:
            system = self.lcs[name].system
            system.params = dataclasses.replace(system.params, learning=False, covering=False)

    def step(self) -> dict:
        """
        Run one step; return its record (and ``'outcome'`` when an episode ended).

        Credit, ``immediate`` (the paper's one-step update): the trainer pays LCS-C's winner
        ``reward`` or ``punishment`` for its switch, and the winner of LCS-1 or LCS-2 for its move
        (the sensed direction). ``bucket_brigade``: in the same step, right after LCS-1's or
        LCS-2's auction, that LCS's winner pays its bid ``B`` (the one its engine charged,
        ``ClassifierSystem.last_bid``) to the LCS-C winner that routed the message to it, and the
        trainer rewards only the LCS that acted on the world: ``reward`` when its move is the
        sensed direction and it is the right one (two cells exactly under emergency), else
        ``punishment``. The record's ``lcs_c_reward`` is then the payment. The performance
        measures do not change with the credit: LCS-C is judged by its switch, LCS-1 and LCS-2
        by their direction.
        """
        if self.architecture == 'flat':
            record = self._flat_step()
        else:
            record = self._hierarchy_step()
        for name, lcs in self.lcs.items():
            cycles = lcs.system.counters['cycles']
            if cycles and cycles % self.population_period == 0 \
                    and self._sampled.get(name) != cycles:
                self._sampled[name] = cycles
                self.population.append(population_row(name, lcs.system, record['step'],
                                                      lcs.offspring_winners))
        return record

    def _hierarchy_step(self) -> dict:
        world, program = self.world, self.program
        step, state, observation = world.step, world.state(), world.observation()
        pretraining = step < self.pretrain_steps
        if self.schedule == 'modular' and step == self.pretrain_steps:
            self.freeze()
        if pretraining:  # LCS-C does not respond; the message goes to the right LCS
            decision, ok_switch = '', None
            lcs = route(observation[0])
        else:
            decision = self.lcs['lcs_c'].respond(observation)
            ok_switch = switch_correct(observation, decision)
            lcs = route(decision)
        acting = self.lcs[lcs]
        action = acting.respond(observation[1:])
        ok_move = move_correct(observation[1:], action)
        payment = payment_of(acting.system) if self.credit == 'bucket_brigade' else 0.0
        rewards = rewards_of(self.credit, program, ok_switch, ok_move, payment)
        if not pretraining:
            self.lcs['lcs_c'].reward(rewards[0])
        acting.reward(rewards[1])
        program.score(ok_switch, lcs, ok_move)
        move, cells = move_of(action), SPECS[lcs].cells
        result = world.apply(move, cells)
        record = make_record(step, state, observation, decision, lcs, action, rewards,
                             (ok_switch is not False, ok_move),
                             applied_fields(move, cells, result.robot, result.light))
        if result.outcome:
            program.episode_end(result.outcome)
            record['outcome'] = result.outcome
        return record

    def _flat_step(self) -> dict:
        world, program = self.world, self.program
        step, state, observation = world.step, world.state(), world.observation()
        flat = self.lcs[FLAT]
        action = flat.respond(observation)
        ok = flat_correct(observation, action)
        reward = program.reward_for(ok)
        flat.reward(reward)
        program.score_flat(ok)
        move, cells = move_and_cells(FLAT, action)
        result = world.apply(move, cells)
        record = flat_record(step, state, observation, action, reward,
                             applied_fields(move, cells, result.robot, result.light))
        if result.outcome:
            program.episode_end(result.outcome)
            record['outcome'] = result.outcome
        return record

    def run(self, steps: int, on_record: Optional[Callable[[dict], None]] = None) -> dict:
        """Run ``steps`` steps; return the trainer's summary."""
        for _ in range(steps):
            record = self.step()
            if on_record:
                on_record(record)
        return self.program.summary()


def check_options(architecture: str, schedule: str, credit: str, pretrain_steps: int = 1000,
                  population_period: int = 100) -> None:
    """Raise ``ValueError`` naming the option when a combination is invalid or meaningless."""
    for name, value, allowed in (('architecture', architecture, ARCHITECTURES),
                                 ('schedule', schedule, SCHEDULES), ('credit', credit, CREDITS)):
        if value not in allowed:
            raise ValueError(f'{name} {value!r}: expected one of {", ".join(allowed)}')
    for name, value in (('pretrain_steps', pretrain_steps),
                        ('population_period', population_period)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f'{name} {value!r}: expected an integer >= 1')
    if architecture == 'flat' and (schedule, credit) != ('holistic', 'immediate'):
        raise ValueError('the flat architecture has one LCS: only schedule holistic and credit '
                         'immediate apply to it')
    if schedule == 'modular' and credit == 'bucket_brigade':
        raise ValueError('schedule modular with credit bucket_brigade: LCS-C would learn only '
                         'from the bids of frozen LCSs, which do not depend on its choice')
