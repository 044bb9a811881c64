"""
The world simulator node: publishes each step's observation and state, applies the moves.

Step 0 goes out once every node of the step loop is discovered (the endpoint counts below).
After that each motion command for the pending step is applied, and the next step is published
once the trainer has recorded this one; a motion command for any other step is dropped. The
pending step is re-sent after ``resend_timeout`` seconds without an answer, so a lost message
never stalls the run.
"""

from __future__ import annotations

import json
import time

from geometry_msgs.msg import PoseArray, TwistStamped
from rmlgs_ros.core.files import has_checkpoint, Journal, read_journal
from rmlgs_ros.core.hierarchy import SPECS, stream_seed
from rmlgs_ros.core.protocol import bits_text, episode_text
from rmlgs_ros.core.world import World
from rmlgs_ros.nodes.common import (ConfigError, EPISODE, EVENT_QOS, LCS_NAMES,
                                    lcs_topic, msg_to_move, OBSERVATION, Parameters, RECORD_QOS,
                                    RmlgsNode, run, state_to_msg, STEP_QOS, STEP_RECORD,
                                    WARN_PERIOD, WORLD_STATE)
from rmlgs_ros.nodes.params import groups
from std_msgs.msg import String


def _endpoints(recorders: int):
    """Return the (count function, topic, at least) that make the step loop ready."""
    subs = [(OBSERVATION, 2), (WORLD_STATE, 1), (EPISODE, 1), (STEP_RECORD, recorders)]
    for lcs in LCS_NAMES:
        subs += [(lcs_topic(lcs, 'action'), 1), (lcs_topic(lcs, 'reward'), 1)]
        if SPECS[lcs].cells:
            subs.append((lcs_topic(lcs, 'input'), 1))
    pubs = [(lcs_topic(lcs, 'cmd_move'), 1) for lcs in LCS_NAMES if SPECS[lcs].cells]
    return [('count_subscribers', t, n) for t, n in subs] + \
        [('count_publishers', t, n) for t, n in pubs]


class WorldNode(RmlgsNode):
    """The RMLGS world as a node."""

    def __init__(self, **kwargs):
        super().__init__('world', **kwargs)
        self.parameters = Parameters(self, groups('world'))  # all read-only
        config = self.parameters.config
        self.steps = config[''].steps
        self.resend_timeout = config[''].resend_timeout
        self.world = World(config['world'], stream_seed(config[''].seed, 'world'))
        path = config['checkpoint'].path
        if config['checkpoint'].resume and path and has_checkpoint(path):
            self._resume(path)
        self.journal = Journal(path) if path else None
        self.max_cells = max(spec.cells for spec in SPECS.values())
        self.started = False
        self.done = False
        self.resends = 0
        self._sent_at = 0.0
        self._endpoints = _endpoints(self.get_parameter('recorders').value + 1)  # + its own
        self.recorded = -1        # the last step the trainer recorded
        self._awaiting = 'move'   # for the pending step: its 'move', then its 'record'
        self._sent = ()           # the messages of the pending step, re-sent on a timeout
        self.obs_pub = self.create_publisher(String, OBSERVATION, STEP_QOS)
        self.state_pub = self.create_publisher(PoseArray, WORLD_STATE, STEP_QOS)
        self.episode_pub = self.create_publisher(String, EPISODE, EVENT_QOS)
        for lcs in LCS_NAMES:
            if SPECS[lcs].cells:
                self.create_subscription(TwistStamped, lcs_topic(lcs, 'cmd_move'), self.on_move,
                                         STEP_QOS)
        self.create_subscription(String, STEP_RECORD, self.on_record, RECORD_QOS)
        self.create_timer(0.05, self._tick)

    def ready(self) -> bool:
        """Whether every endpoint of the step loop is discovered."""
        return all(getattr(self, count)(topic) >= n for count, topic, n in self._endpoints)

    def _tick(self) -> None:
        if self.done:
            return
        if not self.started:
            if self.ready():
                self.started = True
                self.get_logger().info(f'all nodes discovered: step 0 of env type '
                                       f'{self.world.config.env_type}')
                self._publish()
        elif time.monotonic() - self._sent_at > self.resend_timeout:
            self.resends += 1
            self.get_logger().warning(f'no {self._awaiting} for step {self._sent_step}: re-sent',
                                      throttle_duration_sec=WARN_PERIOD)
            self._send()

    def _publish(self) -> None:
        world = self.world
        self._sent_step = world.step
        self._sent = ((self.state_pub, state_to_msg(world.step, world.state())),
                      (self.obs_pub, String(data=bits_text(world.step, world.observation()))))
        self._awaiting = 'move'
        self._send()

    def _send(self) -> None:
        for pub, msg in self._sent:
            pub.publish(msg)
        self._sent_at = time.monotonic()

    def on_record(self, msg: String) -> None:
        """Note that the trainer recorded a step; the next step follows its record."""
        try:
            step = json.loads(msg.data)['step']
        except (ValueError, TypeError, KeyError):
            return self._drop('step record dropped: malformed')
        if isinstance(step, int) and step > self.recorded:
            self.recorded = step
            self._advance()

    def _advance(self) -> None:
        if self._awaiting != 'record' or self.recorded < self.world.step - 1:
            return
        if self.steps and self.world.step >= self.steps:
            self.done = True
            self.get_logger().info(f'finished {self.steps} steps')
        else:
            self._publish()

    def on_move(self, msg: TwistStamped) -> None:
        """Apply the motion command of the pending step; drop any other."""
        try:
            step, move, cells = msg_to_move(msg, self.max_cells)
        except ValueError as e:
            return self._drop(f'motion command dropped: {e}')
        if not self.started or self.done or step != self.world.step \
                or self._awaiting != 'move':
            return self._drop(f'motion command for step {step} dropped: '
                              f'the pending step is {self.world.step}')
        episode = self.world.episode
        result = self.world.apply(move, cells)
        if self.journal:
            self.journal.append(self.world.snapshot())
        if result.outcome:
            self.episode_pub.publish(String(data=episode_text(
                episode, result.outcome, result.episode_steps, step)))
        self._awaiting = 'record'
        self._advance()

    def close(self) -> None:
        """Close the checkpoint journal."""
        if self.journal:
            self.journal.close()

    def _resume(self, path: str) -> None:
        """Go on from the newest whole state of the journal, or refuse to start."""
        try:
            states = read_journal(path, 2)
        except ValueError as e:
            raise ConfigError(f'{self.get_name()}: parameter checkpoint.path: {e}: refusing to '
                              f'start fresh in the middle of a run') from None
        for snapshot in reversed(states):
            try:
                self.world.restore(snapshot)
            except ValueError as e:
                self.get_logger().error(f'checkpoint entry refused, trying the one before: {e}')
                continue
            self.get_logger().info(f'resumed from {path} at step {self.world.step}')
            return
        raise ConfigError(f'{self.get_name()}: parameter checkpoint.path: {path}: no valid '
                          f'state: refusing to start fresh in the middle of a run')


def main(args=None):
    """Run the world simulator."""
    return run(WorldNode, args)
