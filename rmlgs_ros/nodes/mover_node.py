"""
LCS-1 and LCS-2 as nodes: they take LCS-C's forward and move the robot (``~/cmd_move``).

An input is taken only if it is one of the world's observations of its step (heard on
``observation``), so a forged forward moves nothing; one whose observation (or step_done) is late
is held. With the bucket brigade it pays its winner's bid to LCS-C on ``lcs_c/payment`` as it
acts. In the modular schedule it freezes (``lcs.learning`` and ``lcs.covering`` set false) before
it acts on a step after the first ``pretrain_steps``.
"""

import dataclasses
from typing import Optional

from rclpy.parameter import Parameter
from rmlgs_ros import contract as c
from rmlgs_ros.conversions import bits_from_ros, bits_to_ros, move_to_ros, payment_to_ros
from rmlgs_ros.core.world import move_of
from rmlgs_ros.nodes.base import run
from rmlgs_ros.nodes.lcs_node import KEEP, LcsNode


class MoverNode(LcsNode):
    """LCS-1 (``lcs_1``: chase, one cell) or LCS-2 (``lcs_2``: approach, two cells)."""

    def __init__(self, role: str = 'lcs_1', **kwargs):
        super().__init__(role, **kwargs)
        self._observed = {}       # step -> the world's observations (direction bits)
        self._held = {}           # step -> inputs whose observation (or step_done) is late
        self._reopened = None     # a recorded step the world sent again

    @property
    def pays(self) -> bool:
        """Whether its answer pays LCS-C (the bucket brigade)."""
        return self.brigade

    def _connect(self, role: str) -> None:
        self.move_pub = c.advertise(self, c.lcs_topic(role, 'cmd_move'), '~/cmd_move')
        c.subscribe(self, c.lcs_topic(role, 'input'), self.on_input, '~/input')
        c.subscribe(self, c.OBSERVATION, self.on_observation)
        if self.brigade:  # it pays its winner's bid to the LCS-C winner that routed to it
            self.payment_pub = c.advertise(self, c.PAYMENT)
        c.subscribe(self, c.lcs_topic(role, 'reward'), self.on_reward, '~/reward')

    def on_observation(self, msg) -> None:
        """Note the world's observation; an input is taken only if it matches one."""
        try:
            step, bits = bits_from_ros(msg, self.config[''].condition_bits + 1)
        except ValueError as e:
            return self._drop(f'observation dropped: {e}')
        self._world_applied(step - 1)  # the world sends a step once it applied the one before
        pending = self.recorded.last + 1
        if step < pending - KEEP:
            return  # a resend of a recorded step
        if step > pending + 1:
            return self._drop(f'observation for step {step} dropped: the pending step is '
                              f'{pending}')
        if step < pending:
            # The world sends again, unchanged, the step that step_done said was recorded: the
            # world is the reference, so that step is open again (the step_done was forged).
            if step == self.recorded.last and bits[1:] in self._observed.get(step, ()):
                self._reopened = step
                self._take_held()
            return
        # Up to 16 directions a step (as held inputs): the bits' space bounds them, so no flood
        # can push the world's out.
        self._observed.setdefault(step, set()).add(bits[1:])
        self._take_held()

    def _admit(self, step: int, bits: str, pending: int) -> None:
        """Take an input that is the world's observation of a step it may act on; else hold."""
        if not self._may_act_on(step, pending):
            return self._drop(f'input for step {step} dropped: the pending step is {pending}')
        seen = self._observed.get(step, ())
        if step <= pending and seen:
            if bits in seen:
                return self._accept(step, bits)
            return self._drop(f'input for step {step} dropped: {bits} is not the observation')
        self._held.setdefault(step, set()).add(bits)  # its observation (or step_done) is late

    def _may_act_on(self, step: int, pending: int) -> bool:
        """Whether it may act on ``step``: the pending one, the next (held), a reopened one."""
        # Reopened: a recorded step the world sent again (the step_done that moved it was forged).
        return self.last_step <= step <= pending + 1 and (step >= pending
                                                          or step == self._reopened)

    def _moved(self) -> None:
        """Forget the observations of old steps; take a held input that is now pending."""
        pending = self.recorded.last + 1
        for table in (self._observed, self._held):
            for old in [s for s in table if s < pending - KEEP]:
                del table[old]
        self._take_held()

    def _take_held(self) -> None:
        """Take a held input, up to the pending step, that matches its observation."""
        pending = self.recorded.last + 1
        for step in sorted(self._held):
            match = self._held[step] & self._observed.get(step, set())
            if match and self.last_step < step <= pending and step not in self._queued \
                    and (step == pending or step == self._reopened):
                del self._held[step]
                self._accept(step, min(match))

    def _act(self, step: int, message: str) -> None:
        if self.config['experiment'].frozen(step):
            self._freeze()
        super()._act(step, message)

    def _outputs_of(self, step: int, message: str, action: Optional[str],
                    payment: Optional[float] = None) -> list:
        """Return its action, its motion command and (the bucket brigade) its payment."""
        outputs = [(self.action_pub, bits_to_ros(step, action)),
                   (self.move_pub, move_to_ros(step, move_of(action), self.config[''].cells))]
        if self.brigade:
            outputs.append((self.payment_pub, payment_to_ros(step, payment)))
        return outputs

    def _publish_answer(self, outputs: list) -> None:
        """Publish the action first: the trainer records the step on it, the world waits."""
        for pub, out in outputs:
            pub.publish(out)

    def _freeze(self) -> None:
        """Turn learning and covering off: the modular schedule's second phase."""
        params = self.lcs.system.params
        if params.learning or params.covering:
            result = self.set_parameters_atomically([Parameter('lcs.learning', value=False),
                                                     Parameter('lcs.covering', value=False)])
            if not result.successful:  # pragma: no cover - both are valid values
                self.get_logger().error(f'lcs.learning, lcs.covering not set: {result.reason}')
                self.lcs.system.params = dataclasses.replace(params, learning=False,
                                                             covering=False)
            self.get_logger().info('the modular schedule: frozen (lcs.learning and lcs.covering '
                                   'false)')


def main_lcs_1(args=None):
    """Run LCS-1, the chasing behaviour (one cell toward the light)."""
    return run(lambda: MoverNode('lcs_1'), args)


def main_lcs_2(args=None):
    """Run LCS-2, the approaching behaviour (two cells, under emergency)."""
    return run(lambda: MoverNode('lcs_2'), args)
