"""
LCS-C as a node: it reads the world's observation and routes it to LCS-1 or LCS-2.

It forwards the message without its first bit to the LCS that ``route()`` picks for its action
(the rule the trainer judges by). With the bucket brigade its reward is the payment LCS-1 or
LCS-2 sends on ``lcs_c/payment`` as it acts. In the modular schedule it forwards the first
``pretrain_steps`` steps by their emergency bit without responding.
"""

from typing import Optional

from rmlgs_ros import contract as c
from rmlgs_ros.conversions import bits_to_ros, payment_from_ros
from rmlgs_ros.core.roles import MOVERS, route
from rmlgs_ros.nodes.base import run
from rmlgs_ros.nodes.lcs_node import EveryStepNode


class RouterNode(EveryStepNode):
    """LCS-C, the switch between the behaviours."""

    def __init__(self, **kwargs):
        super().__init__('lcs_c', **kwargs)

    def _connect(self, role: str) -> None:
        self.route_pubs = {name: c.advertise(self, c.lcs_topic(name, 'input'))
                           for name in MOVERS}
        c.subscribe(self, c.OBSERVATION, self.on_input)
        if self.brigade:  # paid by LCS-1 or LCS-2
            c.subscribe(self, c.PAYMENT, self.on_payment, '~/payment')
        else:
            c.subscribe(self, c.lcs_topic(role, 'reward'), self.on_reward, '~/reward')

    def on_payment(self, msg) -> None:
        """With the bucket brigade: the payment for the pending step is its reward."""
        try:
            step, amount = payment_from_ros(msg, self.config[''].max_abs_reward)
        except ValueError as e:
            return self._drop(f'payment dropped: {e}')
        self._take_reward(step, amount)

    def _act(self, step: int, message: str) -> None:
        if self.config['experiment'].pretraining(step):
            return self._forward(step, message)
        super()._act(step, message)

    def _forward(self, step: int, message: str) -> None:
        """Route by the emergency bit, no response: the modular schedule's first phase."""
        self.last_step = self.rewarded_step = step  # nothing to wait for
        self._answer = (message, None, None)
        self._outputs = self._outputs_of(step, message, None)
        for pub, out in self._outputs:
            pub.publish(out)

    def _outputs_of(self, step: int, message: str, action: Optional[str],
                    payment: Optional[float] = None) -> list:
        """Return its action and the forward to the LCS route() names (action None: no action)."""
        forward = bits_to_ros(step, message[1:])
        if action is None:  # the modular schedule's first phase
            return [(self.route_pubs[route(message[0])], forward)]
        return [(self.action_pub, bits_to_ros(step, action)),
                (self.route_pubs[route(action)], forward)]  # the trainer judges by that rule

    def _repeat(self, bits: str) -> None:
        super()._repeat(bits)
        if self._answer is not None and bits != self._answer[0] and len(self._outputs) > 1:
            # Another observation of the step it answered (one of the two was forged): forward
            # this one too, so LCS-1/2 can match the world's, and nothing waits.
            self._outputs[1][0].publish(bits_to_ros(self.last_step, bits[1:]))


def main(args=None):
    """Run LCS-C, the switch between the behaviours."""
    return run(RouterNode, args)
