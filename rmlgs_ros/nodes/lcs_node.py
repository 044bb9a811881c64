"""
One classifier system as a ROS 2 node: LCS-C, LCS-1 and LCS-2 are this class, with other params.

It queues each input message (the step and its bits) on its message list and serves one per
cycle, but only once the reward for its previous action has arrived, so the reward for step k is
always applied before it acts on step k+1. Its action goes to ``~/action``; LCS-C (``cells`` 0)
forwards the message without its first bit to the LCS that ``route()`` picks for its action (the
rule the trainer judges by), LCS-1 and LCS-2 publish a motion command on ``~/cmd_move``.

Which step is pending it learns from ``step_done`` (the trainer recorded step k: k+1 is next),
one step at a time (``RecordedSteps``): an input is taken only for the step after the last
recorded one, so a message for any other step (stale, next, far ahead) is dropped and counted and
moves nothing the node keeps. LCS-1 and LCS-2 take an input only if it is one of the world's
observations of that step. A repeated input for the step it already answered re-publishes the
answer (so resends change nothing); anything malformed is dropped with a warning.

The run's instruments (``experiment.*``, ``hierarchy.Options``): the flat architecture's one LCS
(role ``flat``) reads the world's observation as LCS-C does and moves as LCS-1/2 do, the cells
from its speed bit (``move_and_cells``). With the bucket brigade, LCS-1 and LCS-2 pay their
winner's bid to LCS-C on ``lcs_c/payment`` as they act, and LCS-C takes that as its reward. In
the modular schedule LCS-C forwards the first ``pretrain_steps`` steps by their emergency bit
without responding, and LCS-1 and LCS-2 freeze (``lcs.learning`` and ``lcs.covering`` set
false) before they act on a later step. Every ``population_period`` cycles, after the reward,
the node publishes a sample of its store on ``~/population``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Optional

from rclpy.parameter import Parameter
from rmlgs_ros import contract as c
from rmlgs_ros.conversions import (bits_from_ros, bits_to_ros, move_to_ros, payment_from_ros,
                                   payment_to_ros, population_to_ros, reward_from_ros,
                                   step_done_from_ros)
from rmlgs_ros.core.classifier import check_bits, ClassifierSystem, Params
from rmlgs_ros.core.experiment import payment_of, population_row, Responder
from rmlgs_ros.core.files import has_checkpoint, previous
from rmlgs_ros.core.roles import FLAT, FLAT_SPECS, move_and_cells, MOVERS, route, stream_seed
from rmlgs_ros.core.world import move_of
from rmlgs_ros.nodes.base import RmlgsNode, run
from rmlgs_ros.nodes.config import groups
from rmlgs_ros.nodes.parameters import ConfigError, on_set, Parameters

CANDIDATES = 4  # different observations (and held inputs) kept per step
KEEP = 2  # recorded steps whose observations are kept (a forged step_done may come early)
GIVE_UP = 3  # resends of the next input, while waiting for a reward, before going on without it


class RecordedSteps:
    """
    The last step the trainer recorded, as a node of the step loop knows it (from step_done).

    It moves one step at a time: a step_done for the step after the last one moves it, one for
    an older step is a repeat (a resend, or the backlog a late subscriber gets), and one for any
    later step is refused, so no message for a step far ahead can move it.
    """

    def __init__(self, last: int = -1, adopt: bool = False):
        self.last = last
        self._adopt = adopt  # the first one heard may be any later step: where the run is

    def note(self, step: int) -> Optional[bool]:
        """Take a recorded step: True if it moved, None for a repeat, False if refused."""
        adopt, self._adopt = self._adopt, False
        if step == self.last + 1 or (adopt and step > self.last):
            self.last = step
            return True
        return None if step <= self.last else False


class LcsNode(RmlgsNode):
    """A classifier system node; ``role`` (lcs_c, lcs_1, lcs_2, flat) sets the defaults."""

    def __init__(self, role: str = 'lcs_1', **kwargs):
        super().__init__(role, **kwargs)
        self.parameters = Parameters(self, groups(role))
        params = self.parameters.config['lcs']
        p = self.get_parameter
        self.bits = p('condition_bits').value, p('action_bits').value
        self.cells = p('cells').value
        self.max_abs_reward = p('max_abs_reward').value
        self.checkpoint_path = p('checkpoint.path').value
        self.checkpoint_period = p('checkpoint.period').value
        self.options = self.parameters.config['experiment']
        self.flat = role == FLAT  # reads the world's observation and moves (its speed bit)
        spec = FLAT_SPECS[FLAT]
        if self.flat and self.bits != (spec.condition_bits, spec.action_bits):
            raise ConfigError(f'{self.get_name()}: parameters condition_bits, action_bits: the '
                              f'flat LCS reads 5 bits and answers 5 (4 move flags and a speed '
                              f'bit), not {self.bits[0]} and {self.bits[1]}')
        self.brigade = self.options.credit == 'bucket_brigade'
        # It answers every step and its reward may come after the world's next step: the flat
        # LCS (reward and step_done go out together) and LCS-C paid by the bucket brigade. It
        # holds an input of the next step until that step is pending.
        self.holds_next = not self.cells and (self.flat or self.brigade)
        self._sampled = None       # the cycle count of the last population sample
        seed = stream_seed(p('seed').value, self.get_name())
        self.lcs = Responder(ClassifierSystem(*self.bits, params, seed))
        self.last_step = -1       # the last step acted on
        self.pending_step: Optional[int] = None  # acted on, reward not yet applied
        self.rewarded_step = -1
        self._outputs = []        # (publisher, message) of the last step, re-sent on a repeat
        self._answer = None       # (message, action, payment) of last_step: in the checkpoint
        self._queued = set()
        self._observed = {}       # LCS-1/2: step -> the world's observations (direction bits)
        self._held = {}           # LCS-1/2: step -> inputs waiting for their observation
        self._reopened = None     # LCS-1/2: a recorded step the world sent again
        self._acted = False       # it acted since it started
        self._done_early = None   # LCS-C: step_done for its step, before that step's reward
        self._blocked = 0         # resends seen while waiting for a reward
        resumed = p('checkpoint.resume').value and self.checkpoint_path \
            and has_checkpoint(self.checkpoint_path) and self._resume(self.checkpoint_path)
        if not resumed and p('rules_file').value:
            try:
                self._install(self._read_store(p('rules_file').value, params), 'rules_file')
            except ValueError as e:
                raise ConfigError(f'{self.get_name()}: parameter rules_file: {e}') from None

        # Resumed from a checkpoint, the first step_done it hears (the backlog at its start)
        # says where the run is; a fresh node starts at step 0 and follows one step at a time.
        self.recorded = RecordedSteps(self.last_step, adopt=self.last_step >= 0)

        self.action_pub = c.advertise(self, c.lcs_topic(role, 'action'), '~/action')
        if self.cells:
            mover = role if role in MOVERS else MOVERS[0]  # the contract's types of a mover
            self.move_pub = c.advertise(self, c.lcs_topic(mover, 'cmd_move'), '~/cmd_move')
            c.subscribe(self, c.lcs_topic(mover, 'input'), self.on_input, '~/input')
            c.subscribe(self, c.OBSERVATION, self.on_observation)
            if self.brigade:  # it pays its winner's bid to the LCS-C winner that routed to it
                self.payment_pub = c.advertise(self, c.PAYMENT)
        elif self.flat:
            self.move_pub = c.advertise(self, c.lcs_topic(FLAT, 'cmd_move'), '~/cmd_move')
            c.subscribe(self, c.OBSERVATION, self.on_input)
        else:
            self.route_pubs = {name: c.advertise(self, c.lcs_topic(name, 'input'))
                               for name in MOVERS}
            c.subscribe(self, c.OBSERVATION, self.on_input)
        if self.brigade and not self.cells and not self.flat:  # LCS-C: paid by LCS-1 or LCS-2
            c.subscribe(self, c.PAYMENT, self.on_payment, '~/payment')
        else:
            c.subscribe(self, c.lcs_topic(role, 'reward'), self.on_reward, '~/reward')
        self.population_pub = c.advertise(self, c.lcs_topic(role, 'population'),
                                          '~/population')
        c.subscribe(self, c.STEP_DONE, self.on_step_done)
        self.add_on_set_parameters_callback(on_set(self.parameters, self._prepare, self._apply))

    # --- the step loop -----------------------------------------------------------------------

    def on_input(self, msg) -> None:
        """Queue an input of the pending step; answer a repeated one again; drop any other."""
        try:
            step, bits = bits_from_ros(msg, self.bits[0])
        except ValueError as e:
            return self._drop(f'input dropped: {e}')
        if step == self.last_step:  # a resend: answer again, changing nothing
            return self._repeat(bits)
        pending = self.recorded.last + 1
        if step in self._queued:
            return self._blocked_resend()
        if self.holds_next and step == pending + 1 and self.last_step == pending:
            # The world's next step before the trainer's step_done (or the reward): held until
            # it is pending (the reward and step_done may come in either order after it).
            held = self._held.setdefault(step, [])
            if bits not in held and len(held) < CANDIDATES:
                held.append(bits)
            return None
        if step == pending + 1 and not self.cells and self.rewarded_step == self.last_step \
                == pending:
            # LCS-C is done with the pending step (answered and rewarded): only the trainer's
            # step_done is on its way, and the world sends the next step once it has it. That
            # step_done may come after the world's next observation (another publisher): take
            # the observation now instead of waiting for a resend.
            return self._accept(step, bits)
        if step == pending + 1 and not self.cells and self.pending_step == pending \
                and self._done_early == pending:
            # The trainer recorded the pending step and the world sent the next, but the reward
            # is not here: one sent before the trainer matched this node is lost. Ask again, as
            # for a resend of the pending step (the trainer answers its action again).
            return self._blocked_resend()
        # The steps after its last one up to the pending one (a forged step_done may have moved
        # that one early), and for LCS-1/2 the next one, held until it is pending.
        if step < self.last_step or step > pending + 1 or (step == pending + 1 and not self.cells):
            return self._drop(f'input for step {step} dropped: the pending step is {pending}')
        if not self.cells:
            return self._accept(step, bits)
        if step < pending and step != self._reopened:
            return self._drop(f'input for step {step} dropped: the pending step is {pending}')
        seen = self._observed.get(step, ())
        if step <= pending and bits in seen:
            return self._accept(step, bits)
        if seen and step <= pending:
            return self._drop(f'input for step {step} dropped: {bits} is not the observation')
        held = self._held.setdefault(step, set())  # its observation (or step_done) is late
        if len(held) < CANDIDATES:
            held.add(bits)

    def _repeat(self, bits: str) -> None:
        if not self._outputs and self._answer is not None:  # restarted: answer as it did
            self._outputs = self._outputs_of(self.last_step, *self._answer)
        for pub, out in self._outputs:
            pub.publish(out)
        if not self.cells and not self.flat and self._answer is not None \
                and bits != self._answer[0] and len(self._outputs) > 1:
            # Another observation of the step it answered (one of the two was forged): forward
            # this one too, so LCS-1/2 can match the world's, and nothing waits.
            self._outputs[1][0].publish(bits_to_ros(self.last_step, bits[1:]))

    def _blocked_resend(self) -> None:
        if self.pending_step is None:
            return
        self._blocked += 1  # resent while blocked: ask for the reward again
        if self._blocked < GIVE_UP:
            # With the bucket brigade LCS-C's reward is the payment: forward again, so the LCS
            # it routed to answers (and pays) again.
            pub, out = self._outputs[-1 if self.brigade else 0]
            pub.publish(out)
        else:  # the reward is lost for good: go on without it (an implicit 0)
            self.get_logger().warning(f'no reward for step {self.pending_step}: '
                                      'going on without it')
            self.rewarded_step, self.pending_step = self.pending_step, None
            self._sample(self.rewarded_step)
            self._take_early_done()
            self._serve()

    def on_observation(self, msg) -> None:
        """LCS-1/2: note the world's observation; an input is taken only if it matches one."""
        try:
            step, bits = bits_from_ros(msg, self.bits[0] + 1)
        except ValueError as e:
            return self._drop(f'observation dropped: {e}')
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
        seen = self._observed.setdefault(step, set())
        if len(seen) < CANDIDATES:
            seen.add(bits[1:])
        self._take_held()

    def on_step_done(self, msg) -> None:
        """Note that the trainer recorded a step: the next one is pending."""
        try:
            step = step_done_from_ros(msg)
        except ValueError as e:
            return self._drop(f'step_done dropped: {e}')
        if not self.cells and self._acted and step > self.rewarded_step:
            # LCS-C answers every step: a step is recorded only after its reward came here.
            if step == self.last_step:
                self._done_early = step  # taken once that reward is in
                return None
            return self._drop(f'step_done for step {step} dropped: LCS-C did not answer it')
        self._note_done(step)

    def _note_done(self, step: int) -> None:
        moved = self.recorded.note(step)
        if moved is False:
            return self._drop(f'step_done for step {step} dropped: the last recorded step is '
                              f'{self.recorded.last}')
        if moved and self.holds_next:
            pending = self.recorded.last + 1
            held = self._held.pop(pending, None)
            for old in [s for s in self._held if s < pending]:
                del self._held[old]
            if held:
                self._accept(pending, held[0])
        if moved and self.cells:
            pending = self.recorded.last + 1
            for table in (self._observed, self._held):
                for old in [s for s in table if s < pending - KEEP]:
                    del table[old]
            self._take_held()

    def _take_held(self) -> None:
        """LCS-1/2: take a held input, up to the pending step, that matches its observation."""
        pending = self.recorded.last + 1
        for step in sorted(self._held):
            match = self._held[step] & self._observed.get(step, set())
            if match and self.last_step < step <= pending and step not in self._queued \
                    and (step == pending or step == self._reopened):
                del self._held[step]
                self._accept(step, min(match))

    def _accept(self, step: int, bits: str) -> None:
        try:
            self.lcs.system.post([bits], tag=step)
        except ValueError as e:
            return self._drop(f'input for step {step} dropped: {e}')
        self._queued.add(step)
        self._serve()

    def on_reward(self, msg) -> None:
        """Apply the reward for the pending step, then serve the next queued message."""
        try:
            step, reward = reward_from_ros(msg, self.max_abs_reward)
        except ValueError as e:
            return self._drop(f'reward dropped: {e}')
        self._take_reward(step, reward)

    def on_payment(self, msg) -> None:
        """LCS-C with the bucket brigade: the payment for the pending step is its reward."""
        try:
            step, amount = payment_from_ros(msg, self.max_abs_reward)
        except ValueError as e:
            return self._drop(f'payment dropped: {e}')
        self._take_reward(step, amount)

    def _take_reward(self, step: int, reward: float) -> None:
        if step != self.pending_step:
            if step != self.rewarded_step:
                self._drop(f'reward for step {step} dropped: no action pending for it')
            return
        self.lcs.reward(reward)
        self.pending_step, self.rewarded_step = None, step
        self._sample(step)
        if self.checkpoint_period \
                and self.lcs.system.counters['cycles'] % self.checkpoint_period == 0:
            self.save(fsync=False)  # before a held next input is taken (the flat LCS)
        self._take_early_done()
        self._serve()

    def _sample(self, step: int) -> None:
        """Publish a sample of the population every ``population_period`` cycles (as the core)."""
        cycles = self.lcs.system.counters['cycles']
        if cycles and cycles % self.options.population_period == 0 and cycles != self._sampled:
            self._sampled = cycles
            self.population_pub.publish(population_to_ros(population_row(
                self.get_name(), self.lcs.system, step, self.lcs.offspring_winners)))

    def _take_early_done(self) -> None:
        if self._done_early is not None and self._done_early <= self.rewarded_step:
            step, self._done_early = self._done_early, None
            self._note_done(step)

    def _serve(self) -> None:
        system = self.lcs.system
        while self.pending_step is None and len(system.messages):
            message, tag = system.messages.pop()
            self._queued.discard(tag)
            if tag <= self.last_step:
                continue
            self._act(tag, message)

    def _act(self, step: int, message: str) -> None:
        self._blocked = 0
        self._acted = True
        if not self.cells and not self.flat and self.options.pretraining(step):
            return self._forward(step, message)
        if self.cells and self.options.frozen(step):
            self._freeze()
        action = self.lcs.respond(message)
        self.last_step = self.pending_step = step
        payment = payment_of(self.lcs.system) if self.cells and self.brigade else None
        self._answer = (message, action, payment)
        self._outputs = outputs = self._outputs_of(step, message, action, payment)
        # First what the step's next hop waits for: LCS-C's forward (LCS-1/2 act on it), LCS-1/2's
        # action (the trainer records the step on it, and the world waits for the record).
        for pub, out in outputs if self.cells else outputs[::-1]:
            pub.publish(out)

    def _outputs_of(self, step: int, message: str, action: Optional[str],
                    payment: Optional[float] = None) -> list:
        """Return the (publisher, message) pairs of an answer (action None: a forward alone)."""
        if action is None:  # LCS-C in the modular schedule's first phase
            return [(self.route_pubs[route(message[0])], bits_to_ros(step, message[1:]))]
        outputs = [(self.action_pub, bits_to_ros(step, action))]
        if self.cells:
            outputs.append((self.move_pub, move_to_ros(step, move_of(action), self.cells)))
            if self.brigade:
                outputs.append((self.payment_pub, payment_to_ros(step, payment)))
        elif self.flat:
            outputs.append((self.move_pub, move_to_ros(step, *move_and_cells(FLAT, action))))
        else:  # the LCS that route() names: the trainer judges by the same rule
            outputs.append((self.route_pubs[route(action)], bits_to_ros(step, message[1:])))
        return outputs

    def _forward(self, step: int, message: str) -> None:
        """LCS-C in the modular schedule's first phase: route by the emergency bit, no response."""
        self.last_step = self.rewarded_step = step  # nothing to wait for
        self._answer = (message, None, None)
        self._outputs = self._outputs_of(step, message, None)
        for pub, out in self._outputs:
            pub.publish(out)

    def _freeze(self) -> None:
        """LCS-1/2 in the modular schedule's second phase: learning and covering off."""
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

    # --- parameters and the rule store -------------------------------------------------------

    def _prepare(self, config: dict, names: set):
        """Check what the parameters cannot: a new rules_file is read (not yet installed)."""
        path = config[''].rules_file
        if 'rules_file' in names and path:
            try:
                return self._read_store(path, config['lcs'])
            except ValueError as e:
                raise ValueError(f'parameter rules_file: {e}') from None
        return None

    def _apply(self, config: dict, names: set, store) -> None:
        """Apply a whole validated batch of parameters."""
        self.lcs.system.params = config['lcs']
        self.max_abs_reward = config[''].max_abs_reward
        self.checkpoint_path = config['checkpoint'].path
        self.checkpoint_period = config['checkpoint'].period
        if store is not None:
            self._install(store, 'rules_file')

    def _read_store(self, path: str, params: Params):
        """Read and check a rule store for this node; return it, or raise ``ValueError``."""
        scratch = ClassifierSystem(*self.bits, dataclasses.replace(params, initial_size=0))
        extra = scratch.load(path) or {}
        return path, scratch.state(), extra

    def _install(self, store, what: str) -> None:
        """Swap a checked store in; a checkpoint also says where the node was."""
        path, state, extra = store
        if what == 'checkpoint':
            self.last_step = int(extra.get('last_step', self.last_step))
            self.rewarded_step = int(extra.get('rewarded_step', self.rewarded_step))
            self.lcs.offspring_winners = int(extra.get('offspring_winners', 0))
            self._answer = self._checked_answer(extra.get('answer'))
        else:  # another run's rules: none of its steps, nothing pending here
            state = {**state, 'pending': None}
            self.pending_step = None
        self.lcs.system.set_state({**state, 'messages': []})  # the step loop re-sends
        self._queued.clear()
        self.get_logger().info(f'{what} {path} loaded: {self.lcs.system.size} rules, '
                               f'last step {self.last_step}')

    def _checked_answer(self, answer) -> Optional[tuple]:
        """Return a checkpoint's answer of its last step if it is one for this node, else None."""
        try:
            message, action, payment = answer
            check_bits(message, self.bits[0])
            if action is not None:
                check_bits(action, self.bits[1], what='action')
            paid = bool(self.cells and self.brigade and action is not None)  # the bucket brigade
            if paid != (payment is not None) or (paid and not math.isfinite(payment)):
                raise ValueError(f'payment {payment!r}')
        except (TypeError, ValueError):  # none (an older file), or not this node's
            return None
        return message, action, None if payment is None else float(payment)

    def _resume(self, path: str) -> bool:
        """Go on from the checkpoint, or else from the previous one; say what happened."""
        params = self.lcs.system.params
        errors = []
        for candidate in (path, previous(path)):
            try:
                store = self._read_store(candidate, params)
            except ValueError as e:
                errors.append(str(e))
                continue
            if errors:
                self.get_logger().warning(f'checkpoint refused ({errors[0]}): going on from '
                                          f'the previous one')
            self._install(store, 'checkpoint')
            return True
        self.get_logger().error(f'checkpoint refused, starting with a fresh store: {errors[0]}')
        return False

    def save(self, path: Optional[str] = None, fsync: bool = True) -> Optional[str]:
        """Save the rule store and where the node is (atomically) to ``path`` or the checkpoint."""
        path = path or self.checkpoint_path
        if path:
            self.lcs.system.save(path, {'last_step': self.last_step,
                                        'rewarded_step': self.rewarded_step,
                                        'answer': self._answer,
                                        'offspring_winners': self.lcs.offspring_winners},
                                 fsync=fsync,
                                 keep_previous=path == self.checkpoint_path)
        return path or None

    def close(self) -> None:
        """Save the final checkpoint (at shutdown)."""
        try:
            self.save()
        except OSError as e:
            self.get_logger().error(f'checkpoint not saved: {e}')


def main_lcs_c(args=None):
    """Run LCS-C, the switch between the behaviours."""
    return run(lambda: LcsNode('lcs_c'), args)


def main_lcs_1(args=None):
    """Run LCS-1, the chasing behaviour (one cell toward the light)."""
    return run(lambda: LcsNode('lcs_1'), args)


def main_lcs_2(args=None):
    """Run LCS-2, the approaching behaviour (two cells, under emergency)."""
    return run(lambda: LcsNode('lcs_2'), args)


def main_flat(args=None):
    """Run the flat architecture's one LCS (5 bits -> 4 move flags and a speed bit)."""
    return run(lambda: LcsNode(FLAT), args)
