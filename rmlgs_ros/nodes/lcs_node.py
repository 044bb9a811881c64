"""
One classifier system as a ROS 2 node: what LCS-C, LCS-1, LCS-2 and the flat LCS share.

It queues each input (the step and its bits) and serves one per cycle, once the reward for its
previous action has arrived: the reward for step k is applied before it acts on step k+1. Its
action goes to ``~/action``; its role (``RouterNode``, ``MoverNode``, ``FlatNode``) says where its
inputs come from, which it takes for which step, and what else an answer publishes. It learns
the pending step from ``step_done``, one step at a time (``RecordedSteps``), and takes a
step_done only once the world has applied that step (its ``applied``, or its observation of the
next step): a step_done forged ahead of the world changes nothing. A message for a step
it does not take is dropped and counted, a repeated input for the step it answered gets the same
answer again, anything malformed is dropped with a warning. Every ``population_period`` cycles,
after the reward, it publishes a sample of its store on ``~/population``.
"""

import dataclasses
import math
from typing import Optional

from rmlgs_ros import contract as c
from rmlgs_ros.conversions import (applied_from_ros, bits_from_ros, population_to_ros,
                                   reward_from_ros, state_from_ros, step_done_from_ros)
from rmlgs_ros.core.classifier import check_bits, ClassifierSystem, Params
from rmlgs_ros.core.errors import ParameterError
from rmlgs_ros.core.experiment import payment_of, population_row, Responder
from rmlgs_ros.core.files import has_checkpoint, previous
from rmlgs_ros.core.roles import stream_seed
from rmlgs_ros.core.world import observation_of
from rmlgs_ros.nodes.base import RmlgsNode
from rmlgs_ros.nodes.parameters import ConfigError, on_set

CANDIDATES = 4  # held step_done kept (the lowest)
AHEAD = 1000  # steps past what it knew that the world may be heard to have applied (a restart)
KEEP = 2  # recorded steps whose observations are kept (a forged step_done may come early)
GIVE_UP = 3  # resends of the next input, while waiting for a reward, before going on without it


class RecordedSteps:
    """
    The last step the trainer recorded, as a node of the step loop knows it (from step_done).

    It moves only to a step the world has applied, as far as the node heard (``applied``: the
    world's ``applied``, or its observation of the next step), so a step_done forged ahead of
    the world moves nothing; one that comes first is held (the lowest ``CANDIDATES``) until the
    world's message. One for an older step is a repeat (a resend, or the backlog a late
    subscriber gets). It may skip steps: an LCS that lost a step_done takes the next one sent.
    """

    def __init__(self, last: int = -1, adopt: bool = False):
        self.last = self.applied = last
        self.adopting = adopt  # the first one heard may be any later step: where the run is
        self._held = set()

    def note(self, step: int) -> Optional[bool]:
        """Take a recorded step: True if it moved, None for a repeat, False if held."""
        adopt, self.adopting = self.adopting, False
        if step > self.last and (adopt or step <= self.applied):
            self.last = step
            self._held = {s for s in self._held if s > step}
            return True
        if step <= self.last:
            return None
        self._held = set(sorted(self._held | {step})[:CANDIDATES])
        return False

    def world_applied(self, step: int) -> Optional[int]:
        """Note that the world applied ``step``; return the held step_done now due, if one is."""
        if not self.applied < step <= max(self.applied, self.last) + AHEAD:
            return None  # not news, or too far ahead to be the world's
        self.applied = step
        due = [s for s in self._held if s <= step]
        self._held.difference_update(due)
        return max(due) if due else None


class LcsNode(RmlgsNode):
    """
    A classifier system node: its store, step loop and checkpoint; its role class says the rest.

    That is: its topics (``_connect``), which input it takes for which step (``_admit``), and
    what an answer publishes (``_outputs_of``, the action first).
    """

    pays = False  # whether its answer carries a payment to LCS-C (a mover, the bucket brigade)

    def __init__(self, role: str, **kwargs):
        super().__init__(role, **kwargs)
        own = self.config['']
        self._check(own)
        self.lcs = Responder(ClassifierSystem(own.condition_bits, own.action_bits,
                                              self.config['lcs'],
                                              stream_seed(own.seed, self.get_name())))
        self._sampled = None       # the cycle count of the last population sample
        self.last_step = -1       # the last step acted on
        self.pending_step: Optional[int] = None  # acted on, reward not yet applied
        self.rewarded_step = -1
        self._outputs = []        # (publisher, message) of the last step, re-sent on a repeat
        self._answer = None       # (message, action, payment) of last_step: in the checkpoint
        self._queued = set()
        self._acted = False       # it acted since it started
        self._blocked = 0         # resends seen while waiting for a reward
        self._start_store()
        self.recorded = RecordedSteps(self.last_step, adopt=self.last_step >= 0)
        self.action_pub = c.advertise(self, c.lcs_topic(role, 'action'), '~/action')
        self._connect(role)
        self.population_pub = c.advertise(self, c.lcs_topic(role, 'population'),
                                          '~/population')
        c.subscribe(self, c.STEP_DONE, self.on_step_done)
        c.subscribe(self, c.APPLIED, self.on_applied)
        self.add_on_set_parameters_callback(on_set(self.parameters, self._prepare, self._apply))

    def _check(self, own) -> None:
        """Refuse (``ConfigError``) the node's own parameters if they do not fit the role."""

    def _moved(self) -> None:
        """Go on once step_done moved the last recorded step (a held input may be due)."""

    def _take_early_done(self) -> None:
        """Take a step_done that came before its step's reward (nothing by default)."""

    # --- the step loop -----------------------------------------------------------------------

    def on_input(self, msg) -> None:
        """Answer a repeated input again; queue one the role's rules take (``_admit``)."""
        try:
            step, bits = bits_from_ros(msg, self.config[''].condition_bits)
        except ValueError as e:
            return self._drop(f'input dropped: {e}')
        if step == self.last_step:  # a resend: answer again, changing nothing
            return self._repeat(bits)
        if step in self._queued:
            return self._blocked_resend()
        self._world_applied(step - 1)  # the step loop sends a step once the one before is done
        self._admit(step, bits, self.recorded.last + 1)

    def _repeat(self, bits: str) -> None:
        if not self._outputs and self._answer is not None:  # restarted: answer as it did
            self._outputs = self._outputs_of(self.last_step, *self._answer)
        for pub, out in self._outputs:
            pub.publish(out)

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

    def on_step_done(self, msg) -> None:
        """Note that the trainer recorded a step: the next one is pending."""
        try:
            step = step_done_from_ros(msg)
        except ValueError as e:
            return self._drop(f'step_done dropped: {e}')
        self._on_done(step)

    def on_applied(self, msg) -> None:
        """Note that the world applied a step: its step_done may be taken."""
        try:
            step = applied_from_ros(msg)[0]
        except ValueError as e:
            return self._drop(f'applied dropped: {e}')
        self._world_applied(step)

    def _world_applied(self, step: int) -> None:
        """Note that the world applied ``step`` (its ``applied``, or its next observation)."""
        if (due := self.recorded.world_applied(step)) is not None:
            self._note_done(due)

    def _note_done(self, step: int) -> None:
        if self.recorded.note(step):
            self._moved()

    _on_done = _note_done  # a role may hold a step_done (LCS-C: until its reward is in)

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
            step, reward = reward_from_ros(msg, self.config[''].max_abs_reward)
        except ValueError as e:
            return self._drop(f'reward dropped: {e}')
        self._take_reward(step, reward)

    def _take_reward(self, step: int, reward: float) -> None:
        if step != self.pending_step:
            if step != self.rewarded_step:
                self._drop(f'reward for step {step} dropped: no action pending for it')
            return
        self.lcs.reward(reward)
        self.pending_step, self.rewarded_step = None, step
        self._sample(step)
        period = self.config['checkpoint'].period
        if period and self.lcs.system.counters['cycles'] % period == 0:
            self.save(fsync=False, binary=True)  # an archive: cheap at any store size
        self._take_early_done()
        self._serve()

    def _sample(self, step: int) -> None:
        """Publish a sample of the population every ``population_period`` cycles (as the core)."""
        cycles = self.lcs.system.counters['cycles']
        if cycles and cycles % self.config['experiment'].population_period == 0 \
                and cycles != self._sampled:
            self._sampled = cycles
            self.population_pub.publish(population_to_ros(population_row(
                self.get_name(), self.lcs.system, step, self.lcs.offspring_winners)))

    def _serve(self) -> None:
        system = self.lcs.system
        while self.pending_step is None and len(system.messages):
            message, tag = system.messages.pop()
            self._queued.discard(tag)
            if tag <= self.last_step:
                continue
            self._blocked = 0
            self._acted = True
            self._act(tag, message)

    def _act(self, step: int, message: str) -> None:
        action = self.lcs.respond(message)
        self.last_step = self.pending_step = step
        payment = payment_of(self.lcs.system) if self.pays else None
        self._answer = (message, action, payment)
        self._outputs = self._outputs_of(step, message, action, payment)
        self._publish_answer(self._outputs)

    # --- parameters and the rule store -------------------------------------------------------

    def _start_store(self) -> None:
        """Go on from the checkpoint (``checkpoint.resume``), or else start from ``rules_file``."""
        checkpoint, rules_file = self.config['checkpoint'], self.config[''].rules_file
        if checkpoint.resume and checkpoint.path and has_checkpoint(checkpoint.path) \
                and self._resume(checkpoint.path):
            return
        if rules_file:
            try:
                self._install(_read_store(rules_file, self.config[''], self.config['lcs']),
                              'rules_file')
            except ValueError as e:
                raise ConfigError(f'{self.get_name()}: parameter rules_file: {e}') from None

    def _prepare(self, config: dict, names: set):
        """Check what the parameters cannot: a new rules_file is read (not yet installed)."""
        path = config[''].rules_file
        if 'rules_file' in names and path:
            try:
                return _read_store(path, config[''], config['lcs'])
            except ValueError as e:
                raise ParameterError('rules_file', str(e)) from None
        return None

    def _apply(self, config: dict, names: set, store) -> None:
        """Apply a whole validated batch of parameters."""
        self.lcs.system.params = config['lcs']
        if store is not None:
            self._install(store, 'rules_file')

    def _install(self, store, what: str) -> None:
        """Swap a checked store in; a checkpoint also says where the node was."""
        path, state, extra = store
        if what == 'checkpoint':
            self.last_step = int(extra.get('last_step', self.last_step))
            self.rewarded_step = int(extra.get('rewarded_step', self.rewarded_step))
            self.lcs.offspring_winners = int(extra.get('offspring_winners', 0))
            self._answer = _checked_answer(extra.get('answer'), self.config[''], self.pays)
        else:  # another run's rules: none of its steps, nothing pending here
            state = {**state, 'pending': None}
            self.pending_step = None
        self.lcs.system.set_state({**state, 'messages': []})  # the step loop re-sends
        self._queued.clear()
        self.get_logger().info(f'{what} {path} loaded: {self.lcs.system.size} rules, '
                               f'last step {self.last_step}')

    def _resume(self, path: str) -> bool:
        """Go on from the checkpoint, or else from the previous one; say what happened."""
        errors = []
        for candidate in (path, previous(path)):
            try:
                store = _read_store(candidate, self.config[''], self.config['lcs'])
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

    def save(self, path: Optional[str] = None, fsync: bool = True,
             binary: bool = False) -> Optional[str]:
        """Save the store and where the node is, atomically, to ``path`` or the checkpoint."""
        checkpoint = self.config['checkpoint'].path
        path = path or checkpoint
        if path:
            extra = {'last_step': self.last_step, 'rewarded_step': self.rewarded_step,
                     'answer': self._answer, 'offspring_winners': self.lcs.offspring_winners}
            self.lcs.system.save(path, extra, fsync=fsync, keep_previous=path == checkpoint,
                                 binary=binary)
        return path or None

    def close(self) -> None:
        """Save the final checkpoint (at shutdown)."""
        try:
            self.save()
        except OSError as e:
            self.get_logger().error(f'checkpoint not saved: {e}')


def _read_store(path: str, own, params: Params):
    """Read and check a rule store for an LCS of ``own``'s shape; return it, or ``ValueError``."""
    scratch = ClassifierSystem(own.condition_bits, own.action_bits,
                               dataclasses.replace(params, initial_size=0))
    extra = scratch.load(path) or {}
    return path, scratch.state(), extra


def _checked_answer(answer, own, pays: bool) -> Optional[tuple]:
    """Return a checkpoint's answer of its last step if it is one for this LCS, else None."""
    try:
        message, action, payment = answer
        check_bits(message, own.condition_bits)
        if action is not None:
            check_bits(action, own.action_bits, what='action')
        paid = pays and action is not None  # the bucket brigade
        if paid != (payment is not None) or (paid and not math.isfinite(payment)):
            raise ValueError(f'payment {payment!r}')
    except (TypeError, ValueError):  # none (an older file), or not this node's
        return None
    return message, action, None if payment is None else float(payment)


class EveryStepNode(LcsNode):
    """
    An LCS that reads the world's observation and answers every step: LCS-C, the flat LCS.

    It takes an observation only once a world state of its step bears it out (the emergency bit
    by ``world.emergency_distance``, the light's direction from the active robot, as the trainer
    checks it): a forged observation changes nothing unless a forged state agrees. The next
    step's observation and state often come before that step is pending (the world sends it as
    the trainer records this one): they are kept and taken once its step_done is in. A step is
    recorded only after its reward came here, so a step_done for its step before that reward is
    taken once the reward is in.
    """

    def __init__(self, role: str, **kwargs):
        super().__init__(role, **kwargs)
        self._heard = {}  # step -> observations heard, and those its world states make
        c.subscribe(self, c.WORLD_STATE, self.on_state)

    _done_early = None  # step_done for its step, before that step's reward

    def _publish_answer(self, outputs: list) -> None:
        """Publish an answer: first what the step's next hop waits for, the action last."""
        for pub, out in outputs[::-1]:
            pub.publish(out)

    def on_state(self, msg) -> None:
        """Note the observation a world state of a step it may take makes."""
        try:
            step, state = state_from_ros(msg)
        except ValueError as e:
            return self._drop(f'world state dropped: {e}')
        if (heard := self._heard_of(step)) is not None:
            heard[1].add(observation_of(state, self.config['world'].emergency_distance))
            self._take_agreeing()

    def _admit(self, step: int, bits: str, pending: int) -> None:
        """Keep an observation up to the next step; for the next, ask for a lost reward."""
        observations = self._heard_of(step)
        if observations is None:
            return self._drop(f'input for step {step} dropped: the pending step is {pending}')
        if bits not in observations[0]:
            observations[0].append(bits)  # in the order heard: the world's first, as a rule
        if step == pending + 1 and self._reward_lost(pending):
            return self._blocked_resend()
        self._take_agreeing()

    def _heard_of(self, step: int) -> Optional[tuple]:
        """Return what was heard of ``step`` if it may take it (up to the next step), else None."""
        # Up to 32 observations of each kind: the bits' space bounds them, so no flood can push
        # the world's out. A forged step_done may have moved the pending step early.
        if not self.last_step < step <= self.recorded.last + 2:
            return None
        return self._heard.setdefault(step, ([], set()))

    def _moved(self) -> None:
        self._take_agreeing()

    def _take_agreeing(self) -> None:
        """Take the first observation a world state bears out, of a step up to the pending one."""
        for step in sorted(s for s in self._heard if self.last_step < s <= self.recorded.last + 1):
            observations, states = self._heard[step]
            agreeing = [bits for bits in observations if bits in states]
            if agreeing:
                for old in [s for s in self._heard if s <= step]:
                    for bits in set(self._heard.pop(old)[0]) - {agreeing[0]}:
                        self._drop(f'observation {bits} of step {old} dropped: no world state '
                                   'bears it out')
                return self._accept(step, agreeing[0])

    def _reward_lost(self, pending: int) -> bool:
        """Whether the next step asks for the reward again: the pending one is recorded."""
        # A reward sent before the trainer matched this node is lost: the action is sent again.
        return self.pending_step == pending and self._done_early == pending

    def _on_done(self, step: int) -> None:
        if self._acted and step > self.rewarded_step:  # not rewarded here yet
            if step == self.last_step:
                self._done_early = step  # taken once that reward is in
                return None
            return self._drop(f'step_done for step {step} dropped: LCS-C did not answer it')
        self._note_done(step)

    def _take_early_done(self) -> None:
        if self._done_early is not None and self._done_early <= self.rewarded_step:
            step, self._done_early = self._done_early, None
            self._note_done(step)
