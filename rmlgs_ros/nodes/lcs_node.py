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
"""

from __future__ import annotations

import dataclasses
from typing import Optional

from rmlgs_ros import contract as c
from rmlgs_ros.conversions import (bits_from_ros, bits_to_ros, move_to_ros, reward_from_ros,
                                   step_done_from_ros)
from rmlgs_ros.core.classifier import ClassifierSystem, Params
from rmlgs_ros.core.files import has_checkpoint, previous
from rmlgs_ros.core.hierarchy import MOVERS, Responder, route, stream_seed
from rmlgs_ros.core.world import move_of
from rmlgs_ros.nodes.common import (ConfigError, on_set, Parameters, RecordedSteps, RmlgsNode,
                                    run)
from rmlgs_ros.nodes.params import groups

CANDIDATES = 4  # different observations (and held inputs) kept per step
KEEP = 2  # recorded steps whose observations are kept (a forged step_done may come early)
GIVE_UP = 3  # resends of the next input, while waiting for a reward, before going on without it


class LcsNode(RmlgsNode):
    """A classifier system node; ``role`` (lcs_c, lcs_1, lcs_2) only sets the defaults."""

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
        seed = stream_seed(p('seed').value, self.get_name())
        self.lcs = Responder(ClassifierSystem(*self.bits, params, seed))
        self.last_step = -1       # the last step acted on
        self.pending_step: Optional[int] = None  # acted on, reward not yet applied
        self.rewarded_step = -1
        self._outputs = []        # (publisher, message) of the last step, re-sent on a repeat
        self._acted_on = None     # the message it acted on for last_step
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
        else:
            self.route_pubs = {name: c.advertise(self, c.lcs_topic(name, 'input'))
                               for name in MOVERS}
            c.subscribe(self, c.OBSERVATION, self.on_input)
        c.subscribe(self, c.lcs_topic(role, 'reward'), self.on_reward, '~/reward')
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
        for pub, out in self._outputs:
            pub.publish(out)
        if not self.cells and self._acted_on is not None and bits != self._acted_on \
                and len(self._outputs) > 1:
            # Another observation of the step it answered (one of the two was forged): forward
            # this one too, so LCS-1/2 can match the world's, and nothing waits.
            self._outputs[1][0].publish(bits_to_ros(self.last_step, bits[1:]))

    def _blocked_resend(self) -> None:
        if self.pending_step is None:
            return
        self._blocked += 1  # resent while blocked: ask for the reward again
        if self._blocked < GIVE_UP:
            self._outputs[0][0].publish(self._outputs[0][1])
        else:  # the reward is lost for good: go on without it (an implicit 0)
            self.get_logger().warning(f'no reward for step {self.pending_step}: '
                                      'going on without it')
            self.rewarded_step, self.pending_step = self.pending_step, None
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
        if step != self.pending_step:
            if step != self.rewarded_step:
                self._drop(f'reward for step {step} dropped: no action pending for it')
            return
        self.lcs.reward(reward)
        self.pending_step, self.rewarded_step = None, step
        self._take_early_done()
        if self.checkpoint_period \
                and self.lcs.system.counters['cycles'] % self.checkpoint_period == 0:
            self.save(fsync=False)
        self._serve()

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
        action = self.lcs.respond(message)
        self.last_step = self.pending_step = step
        self._acted_on = message
        outputs = [(self.action_pub, bits_to_ros(step, action))]
        if self.cells:
            outputs.append((self.move_pub, move_to_ros(step, move_of(action), self.cells)))
        else:  # the LCS that route() names: the trainer judges by the same rule
            outputs.append((self.route_pubs[route(action)], bits_to_ros(step, message[1:])))
        self._outputs = outputs
        for pub, out in outputs:
            pub.publish(out)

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
        else:  # another run's rules: none of its steps, nothing pending here
            state = {**state, 'pending': None}
            self.pending_step = None
        self.lcs.system.set_state({**state, 'messages': []})  # the step loop re-sends
        self._queued.clear()
        self.get_logger().info(f'{what} {path} loaded: {self.lcs.system.size} rules, '
                               f'last step {self.last_step}')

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
                                        'rewarded_step': self.rewarded_step}, fsync=fsync,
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
