"""
The flat architecture's one LCS as a node: it reads the world's observation and moves the robot.

It reads the observation as LCS-C does and moves as LCS-1/2 do, the cells from its speed bit
(``move_and_cells``).
"""

from typing import Optional

from rmlgs_ros import contract as c
from rmlgs_ros.conversions import bits_to_ros, move_to_ros
from rmlgs_ros.core.roles import FLAT, FLAT_SPECS, move_and_cells
from rmlgs_ros.nodes.base import run
from rmlgs_ros.nodes.lcs_node import EveryStepNode
from rmlgs_ros.nodes.parameters import ConfigError


class FlatNode(EveryStepNode):
    """The flat LCS: 5 bits -> 4 move flags and a speed bit."""

    def __init__(self, **kwargs):
        super().__init__(FLAT, **kwargs)

    def _check(self, own) -> None:
        spec = FLAT_SPECS[FLAT]
        if (own.condition_bits, own.action_bits) != (spec.condition_bits, spec.action_bits):
            raise ConfigError(f'{self.get_name()}: parameters condition_bits, action_bits: the '
                              f'flat LCS reads 5 bits and answers 5 (4 move flags and a speed '
                              f'bit), not {own.condition_bits} and {own.action_bits}')

    def _connect(self, role: str) -> None:
        self.move_pub = c.advertise(self, c.lcs_topic(FLAT, 'cmd_move'), '~/cmd_move')
        c.subscribe(self, c.OBSERVATION, self.on_input)
        c.subscribe(self, c.lcs_topic(role, 'reward'), self.on_reward, '~/reward')

    def _outputs_of(self, step: int, message: str, action: Optional[str],
                    payment: Optional[float] = None) -> list:
        """Return its action and its motion command."""
        return [(self.action_pub, bits_to_ros(step, action)),
                (self.move_pub, move_to_ros(step, *move_and_cells(FLAT, action)))]


def main(args=None):
    """Run the flat architecture's one LCS (5 bits -> 4 move flags and a speed bit)."""
    return run(FlatNode, args)
