"""
One classifier system as a ROS 2 node: LCS-C, LCS-1 and LCS-2 are this class, with other params.

It queues each input message (``step=k bits=...``) on its message list and serves one per cycle,
but only once the reward for its previous action has arrived, so the reward for step k is always
applied before it acts on step k+1. Its action goes to ``~/action``; LCS-C (``cells`` 0) forwards
the message without its first bit to the route that its action picks, LCS-1 and LCS-2 publish a
motion command on ``~/cmd_move``. A repeated input for the step it already answered re-publishes
the answer (so resends change nothing); anything malformed or stale is dropped with a warning.
"""

from __future__ import annotations

import dataclasses
from typing import Optional

from geometry_msgs.msg import TwistStamped
from rmlgs_ros.core.classifier import ClassifierSystem, Params
from rmlgs_ros.core.files import has_checkpoint, previous
from rmlgs_ros.core.hierarchy import Responder, stream_seed
from rmlgs_ros.core.protocol import bits_text, parse_bits, parse_reward
from rmlgs_ros.core.world import move_of
from rmlgs_ros.nodes.common import (ConfigError, move_to_msg, OBSERVATION, on_set, Parameters,
                                    RmlgsNode, run, STEP_QOS)
from rmlgs_ros.nodes.params import groups
from std_msgs.msg import String

WINDOW = 16  # steps of observations kept, and inputs held while their observation is late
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
        self.routes = list(p('routes').value)
        self.max_abs_reward = p('max_abs_reward').value
        self.checkpoint_path = p('checkpoint.path').value
        self.checkpoint_period = p('checkpoint.period').value
        seed = stream_seed(p('seed').value, self.get_name())
        self.lcs = Responder(ClassifierSystem(*self.bits, params, seed))
        self.last_step = -1       # the last step acted on
        self.pending_step: Optional[int] = None  # acted on, reward not yet applied
        self.rewarded_step = -1
        self._outputs = []        # (publisher, message) of the last step, re-sent on a repeat
        self._queued = set()
        self._resync = None       # LCS-C: an unexpected step seen once (twice: the world's)
        self._observed = {}       # LCS-1/2: step -> direction bits of the world's observations
        self._held = {}           # LCS-1/2: step -> inputs waiting for its observation
        self._blocked = 0         # resends seen while waiting for a reward
        resumed = p('checkpoint.resume').value and self.checkpoint_path \
            and has_checkpoint(self.checkpoint_path) and self._resume(self.checkpoint_path)
        if not resumed and p('rules_file').value:
            try:
                self._install(self._read_store(p('rules_file').value, params), 'rules_file')
            except ValueError as e:
                raise ConfigError(f'{self.get_name()}: parameter rules_file: {e}') from None

        self.action_pub = self.create_publisher(String, '~/action', STEP_QOS)
        if self.cells:
            self.move_pub = self.create_publisher(TwistStamped, '~/cmd_move', STEP_QOS)
        else:
            self.route_pubs = [self.create_publisher(String, t, STEP_QOS) for t in self.routes]
        self.create_subscription(String, p('input_topic').value, self.on_input, STEP_QOS)
        if self.cells:
            self.create_subscription(String, OBSERVATION, self.on_observation, STEP_QOS)
        self.create_subscription(String, '~/reward', self.on_reward, STEP_QOS)
        self.add_on_set_parameters_callback(on_set(self.parameters, self._prepare, self._apply))

    # --- the step loop -----------------------------------------------------------------------

    def on_input(self, msg: String) -> None:
        """Queue a new input; answer a repeated one again; drop stale or malformed ones."""
        try:
            step, bits = parse_bits(msg.data, self.bits[0])
        except ValueError as e:
            return self._drop(f'input dropped: {e}')
        if step < self.last_step:
            return self._drop(f'input for step {step} dropped: already at step {self.last_step}')
        if step == self.last_step:  # a resend: answer again, changing nothing
            for pub, out in self._outputs:
                pub.publish(out)
        elif step in self._queued:
            if self.pending_step is not None:  # resent while blocked: ask for the reward again
                self._blocked += 1
                if self._blocked < GIVE_UP:
                    self._outputs[0][0].publish(self._outputs[0][1])
                else:  # the reward is lost for good: go on without it (an implicit 0)
                    self.get_logger().warning(f'no reward for step {self.pending_step}: '
                                              f'going on without it')
                    self.pending_step = None
                    self._serve()
        elif self._known(step, bits):
            self._accept(step, bits)

    def on_observation(self, msg: String) -> None:
        """LCS-1/2: note the world's observation; an input is taken only if it matches one."""
        try:
            step, bits = parse_bits(msg.data, self.bits[0] + 1)
        except ValueError as e:
            return self._drop(f'observation dropped: {e}')
        self._observed[step] = bits[1:]
        for old in [s for s in self._observed if s < step - WINDOW]:
            del self._observed[old]
        for old in [s for s in self._held if s < step]:
            del self._held[old]
        held = self._held.pop(step, ())
        if bits[1:] in held and step > self.last_step:
            self._accept(step, bits[1:])

    def _known(self, step: int, bits: str) -> bool:
        """Whether an input belongs to the run: the next step (LCS-C), an observed one (others)."""
        if not self.cells:
            if self.last_step < 0 or step == self.last_step + 1 or step == self._resync:
                return True
            self._resync = step
            self._drop(f'input for step {step} dropped: the next step is {self.last_step + 1}')
            return False
        seen = self._observed.get(step)
        if seen is None:
            latest = max(self._observed, default=None)
            if latest is not None and not latest < step <= latest + 1:
                self._drop(f'input for step {step} dropped: no such observation')
            elif len(self._held) < WINDOW or step in self._held:
                candidates = self._held.setdefault(step, set())  # the observation may be late
                if len(candidates) < WINDOW:
                    candidates.add(bits)
            return False
        if seen != bits:
            self._drop(f'input for step {step} dropped: {bits} is not the observation {seen}')
            return False
        return True

    def _accept(self, step: int, bits: str) -> None:
        try:
            self.lcs.system.post([bits], tag=step)
        except ValueError as e:
            return self._drop(f'input for step {step} dropped: {e}')
        self._queued.add(step)
        self._resync = None
        self._serve()

    def on_reward(self, msg: String) -> None:
        """Apply the reward for the pending step, then serve the next queued message."""
        try:
            step, reward = parse_reward(msg.data, self.max_abs_reward)
        except ValueError as e:
            return self._drop(f'reward dropped: {e}')
        if step != self.pending_step:
            if step != self.rewarded_step:
                self._drop(f'reward for step {step} dropped: no action pending for it')
            return
        self.lcs.reward(reward)
        self.pending_step, self.rewarded_step = None, step
        if self.checkpoint_period \
                and self.lcs.system.counters['cycles'] % self.checkpoint_period == 0:
            self.save(fsync=False)
        self._serve()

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
        action = self.lcs.respond(message)
        self.last_step = self.pending_step = step
        outputs = [(self.action_pub, String(data=bits_text(step, action)))]
        if self.cells:
            outputs.append((self.move_pub, move_to_msg(step, move_of(action), self.cells)))
        else:
            forward = String(data=bits_text(step, message[1:]))
            outputs.append((self.route_pubs[int(action, 2) % len(self.route_pubs)], forward))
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
