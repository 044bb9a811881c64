"""
The two-level hierarchy of RMLGS (section 4), and the whole experiment as one pure loop.

LCS-C reads the 5-bit environmental message and answers 1 bit: ``0`` sends the 4 direction bits
to LCS-1 (chase: one cell toward the light), ``1`` to LCS-2 (approach: two cells, under
emergency). LCS-1 and LCS-2 answer a 4-flag move. The ROS 2 nodes run exactly these steps, one
node each; ``Experiment`` runs them in one loop with no ROS at all (the reference the distributed
run is checked against, and the pure-core benchmark).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Dict, Optional
import zlib

from rmlgs_ros.core.classifier import ClassifierSystem, Params
from rmlgs_ros.core.record import make_record
from rmlgs_ros.core.reinforcement import judge, ReinforcementProgram, TrainerConfig
from rmlgs_ros.core.world import move_of, World, WorldConfig


@dataclasses.dataclass(frozen=True)
class LcsSpec:
    """The shape of one classifier system of the hierarchy."""

    condition_bits: int
    action_bits: int
    cells: int  # cells moved per step; 0 for LCS-C, which routes instead of moving


SPECS = {'lcs_c': LcsSpec(5, 1, 0), 'lcs_1': LcsSpec(4, 4, 1), 'lcs_2': LcsSpec(4, 4, 2)}
MOVERS = tuple(name for name, spec in SPECS.items() if spec.cells)  # LCS-1, LCS-2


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

    def respond(self, message: str) -> str:
        """Return the winner's action, or all zeros when no rule matched (covering off)."""
        return self.system.act(message) or '0' * self.system.action_bits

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
                 params: Optional[Dict[str, Params]] = None, seed: int = 0):
        params = params or {}
        self.world = World(world, stream_seed(seed, 'world'))
        self.program = ReinforcementProgram(trainer)
        self.lcs = {name: Responder(ClassifierSystem(spec.condition_bits, spec.action_bits,
                                                     params.get(name, Params()),
                                                     stream_seed(seed, name)))
                    for name, spec in SPECS.items()}

    def step(self) -> dict:
        """Run one step; return its record (and ``'outcome'`` when an episode ended)."""
        world, program = self.world, self.program
        step, state, observation = world.step, world.state(), world.observation()
        decision = self.lcs['lcs_c'].respond(observation)
        lcs = route(decision)
        action = self.lcs[lcs].respond(observation[1:])
        correct = judge('lcs_c', observation, decision), judge(lcs, observation, action)
        rewards = tuple(program.reward_for(ok) for ok in correct)
        self.lcs['lcs_c'].reward(rewards[0])
        self.lcs[lcs].reward(rewards[1])
        program.score(correct[0], lcs, correct[1])
        record = make_record(step, state, observation, decision, lcs, action, rewards, correct)
        result = world.apply(move_of(action), SPECS[lcs].cells)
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
