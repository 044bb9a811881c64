"""
The whole experiment as one pure loop: the two-level hierarchy of RMLGS (section 4).

The ROS 2 nodes run exactly these steps, one node each; ``Experiment`` runs them with no ROS
(the reference the distributed run is checked against), with the same ``Options``: the flat
architecture, the modular schedule, the bucket brigade and the population samples
(docs/architecture.md, Variants).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Dict, Optional

from rmlgs_ros.core.classifier import ClassifierSystem, Params
from rmlgs_ros.core.record import applied_fields, flat_record, make_record
from rmlgs_ros.core.reinforcement import (flat_correct, FLAT_MEASURES, MEASURES, move_correct,
                                          ReinforcementProgram, switch_correct, TrainerConfig)
from rmlgs_ros.core.roles import (FLAT, FLAT_SPECS, move_and_cells, Options, rewards_of, route,
                                  SPECS, stream_seed)
from rmlgs_ros.core.world import move_of, World, WorldConfig


def payment_of(system: ClassifierSystem) -> float:
    """Return what an acting LCS's winner pays to LCS-C's (its bid; 0 when none won)."""
    return system.last_bid if system.pending else 0.0


def population_row(name: str, system: ClassifierSystem, step: int,
                   offspring_winners: int = 0) -> dict:
    """
    Return one sample of an LCS's population (``POPULATION_FIELDS``).

    The store's size, its distinct (condition, action) pairs, the mean fraction of non-``#``
    positions, and the cumulative counters: the engine's and ``offspring_winners`` (cycles whose
    winner was a GA child).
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
    """The world, the LCS and the trainer in one loop (each LCS ``params``, else ``preset``)."""

    def __init__(self, world: WorldConfig = WorldConfig(),
                 trainer: TrainerConfig = TrainerConfig(),
                 params: Optional[Dict[str, Params]] = None, seed: int = 0,
                 options: Options = Options(), preset: str = 'default'):
        params, engine = params or {}, Params.preset(preset)  # of each LCS params does not name
        self.options = options
        self.population: list = []
        self._sampled: Dict[str, int] = {}
        self.world = World(world, stream_seed(seed, 'world'))
        flat = options.architecture == 'flat'
        self.program = ReinforcementProgram(trainer, FLAT_MEASURES if flat else MEASURES)
        specs = FLAT_SPECS if flat else SPECS
        self.lcs = {name: Responder(ClassifierSystem(spec.condition_bits, spec.action_bits,
                                                     params.get(name, engine),
                                                     stream_seed(seed, name)))
                    for name, spec in specs.items()}

    def freeze(self, names=('lcs_1', 'lcs_2')) -> None:
        """Turn learning and covering off for ``names``: from now on their stores never change."""
        for name in names:
            system = self.lcs[name].system
            system.params = dataclasses.replace(system.params, learning=False, covering=False)

    def step(self) -> dict:
        """
        Run one step; return its record (and ``'outcome'`` when an episode ended).

        Credit ``immediate``: the trainer pays LCS-C's winner for its switch, the acting
        LCS's for its direction. ``bucket_brigade``: the acting LCS's winner pays its bid to
        LCS-C's (the record's ``lcs_c_reward``), and the trainer pays only the acting LCS, for
        the whole step. The measures do not change with the credit.
        """
        flat = self.options.architecture == 'flat'
        record, outcome = self._flat_step() if flat else self._hierarchy_step()
        if outcome:
            self.program.episode_end(outcome)
            record['outcome'] = outcome
        for name, lcs in self.lcs.items():
            cycles = lcs.system.counters['cycles']
            if cycles and cycles % self.options.population_period == 0 \
                    and self._sampled.get(name) != cycles:
                self._sampled[name] = cycles
                self.population.append(population_row(name, lcs.system, record['step'],
                                                      lcs.offspring_winners))
        return record

    def _hierarchy_step(self) -> tuple:
        world, program = self.world, self.program
        step, state, observation = world.step, world.state(), world.observation()
        options = self.options
        pretraining = options.pretraining(step)
        if options.schedule == 'modular' and step == options.pretrain_steps:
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
        payment = payment_of(acting.system) if options.credit == 'bucket_brigade' else 0.0
        rewards = rewards_of(options.credit, program, ok_switch, ok_move, payment)
        if not pretraining:
            self.lcs['lcs_c'].reward(rewards[0])
        acting.reward(rewards[1])
        program.score(ok_switch, lcs, ok_move)
        move, cells = move_of(action), SPECS[lcs].cells
        result = world.apply(move, cells)
        return make_record(step, state, observation, decision, lcs, action, rewards,
                           (ok_switch is not False, ok_move),
                           applied_fields(move, cells, result.robot, result.light)), result.outcome

    def _flat_step(self) -> tuple:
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
        return flat_record(step, state, observation, action, reward,
                           applied_fields(move, cells, result.robot, result.light)), result.outcome

    def run(self, steps: int, on_record: Optional[Callable[[dict], None]] = None) -> dict:
        """Run ``steps`` steps; return the trainer's summary."""
        for _ in range(steps):
            record = self.step()
            if on_record:
                on_record(record)
        return self.program.summary()
