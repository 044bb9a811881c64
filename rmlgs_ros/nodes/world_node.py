"""
The world simulator node: publishes each step's observation and state, applies the moves.

Step 0 goes out once every node of the step loop is discovered (the endpoint counts below).
After that each motion command for the pending step is applied, and the next step is published
once the trainer has recorded this one; a motion command for any other step is dropped. The
pending step is re-sent after ``resend_timeout`` seconds without an answer, so a lost message
never stalls the run.
"""

from __future__ import annotations

import time

from rmlgs_ros import contract as c
from rmlgs_ros.conversions import (bits_to_ros, episode_to_ros, grant_from_ros, move_from_ros,
                                   state_to_ros, step_done_from_ros)
from rmlgs_ros.core.files import has_checkpoint, Journal, read_journal
from rmlgs_ros.core.hierarchy import MOVERS, SPECS, stream_seed
from rmlgs_ros.core.world import World
from rmlgs_ros.nodes.common import ConfigError, Parameters, RmlgsNode, run, WARN_PERIOD
from rmlgs_ros.nodes.params import groups
from std_msgs.msg import UInt32MultiArray

WAIT_LOG_PERIOD = 3.0  # seconds between the lines saying what step 0 still waits for


def _endpoints(recorders: int):
    """Return the (count function, topic, at least) that make the step loop ready."""
    # step_done: the world itself and the three LCS; step_record: the recorders (the supervisor).
    subs = [(c.OBSERVATION, 2), (c.WORLD_STATE, 1), (c.EPISODE, 1), (c.STEP_RECORD, recorders),
            (c.STEP_DONE, 1 + len(SPECS))]
    for lcs in SPECS:
        subs += [(c.lcs_topic(lcs, 'action'), 1), (c.lcs_topic(lcs, 'reward'), 1)]
        if lcs in MOVERS:
            subs.append((c.lcs_topic(lcs, 'input'), 1))
    pubs = [(c.lcs_topic(lcs, 'cmd_move'), 1) for lcs in MOVERS]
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
        self._endpoints = _endpoints(self.get_parameter('recorders').value)
        self._awaiting = 'move'   # for the pending step: its 'move', then its 'record'
        self._sent = ()           # the messages of the pending step, re-sent on a timeout
        self._sent_step = self.world.step
        self._done_step = None    # the step the trainer last said was recorded (step_done)
        self.obs_pub = c.advertise(self, c.OBSERVATION)
        self.state_pub = c.advertise(self, c.WORLD_STATE)
        self.episode_pub = c.advertise(self, c.EPISODE)
        for lcs in MOVERS:
            c.subscribe(self, c.lcs_topic(lcs, 'cmd_move'), self.on_move)
        c.subscribe(self, c.STEP_DONE, self.on_step_done)
        self._grants, self._granters = {}, 0  # reader -> the last step it allows; how many
        self.create_subscription(UInt32MultiArray, c.RECORDED, self.on_grant, c.GRANT_QOS)
        self._born = time.monotonic()
        self.create_timer(0.05, self._tick)

    def ready(self) -> bool:
        """Whether every endpoint of the step loop is discovered."""
        return all(getattr(self, count)(topic) >= n for count, topic, n in self._endpoints)

    def waiting_for(self) -> str:
        """Say which nodes and endpoints of the step loop are not discovered yet."""
        ns = self.get_namespace()
        present = {n for n, node_ns in self.get_node_names_and_namespaces() if node_ns == ns}
        nodes = [n for n in ('trainer', *SPECS) if n not in present]
        ends = [f'{topic} {count[6:-1]} ({have} of {n})' for count, topic, n in self._endpoints
                if (have := getattr(self, count)(topic)) < n]
        return (f'nodes {", ".join(nodes)}; ' if nodes else '') + 'endpoints ' + ', '.join(ends)

    def on_grant(self, msg: UInt32MultiArray) -> None:
        """Note how far a recorder lets the world run (flow control, ``contract.RECORDED``)."""
        try:
            reader, allowed = grant_from_ros(msg)
        except ValueError as e:
            return self._drop(f'grant dropped: {e}')
        self._grants[reader] = allowed
        self._advance()

    def _held_back(self) -> bool:
        """Whether a recorder has not allowed the pending step yet."""
        if not self._granters:
            return False
        allowed = min(self._grants.values()) if len(self._grants) >= self._granters else -1
        return self.world.step > allowed

    def _tick(self) -> None:
        self._granters = self.count_publishers(c.RECORDED)
        if self.done:
            return
        if not self.started:
            if not self.ready():
                if time.monotonic() - self._born > WAIT_LOG_PERIOD:
                    self.get_logger().info(f'waiting for {self.waiting_for()}',
                                           throttle_duration_sec=WAIT_LOG_PERIOD)
            else:
                self.started = True
                self.get_logger().info(f'all nodes discovered: step 0 of env type '
                                       f'{self.world.config.env_type}')
                self._publish()
        elif time.monotonic() - self._sent_at > self.resend_timeout and not (
                self._awaiting == 'record' and self._done_step == self._sent_step):
            self.resends += 1
            self.get_logger().warning(f'no {self._awaiting} for step {self._sent_step}: re-sent',
                                      throttle_duration_sec=WARN_PERIOD)
            self._send()

    def _publish(self) -> None:
        world = self.world
        self._sent_step = world.step
        self._sent = ((self.state_pub, state_to_ros(world.step, world.state())),
                      (self.obs_pub, bits_to_ros(world.step, world.observation())))
        self._awaiting = 'move'
        self._send()

    def _send(self) -> None:
        for pub, msg in self._sent:
            pub.publish(msg)
        self._sent_at = time.monotonic()

    def on_step_done(self, msg) -> None:
        """Send the next step once the trainer recorded the pending one."""
        try:
            step = step_done_from_ros(msg)
        except ValueError as e:
            return self._drop(f'step_done dropped: {e}')
        if step == self._sent_step:  # it may come before the move comes here
            self._done_step = step
            self._advance()
        elif step > self._sent_step:  # not the pending step: a forgery or a stray, no effect
            self._drop(f'step_done for step {step} dropped: the pending step is '
                       f'{self._sent_step}')

    def _advance(self) -> None:
        """Go on to the next step once the pending one is applied, recorded and allowed."""
        if self.done or self._awaiting != 'record' or self._done_step != self._sent_step \
                or self._held_back():
            return
        if self.steps and self.world.step >= self.steps:
            self.done = True
            world = self.world  # the last word: every ended episode was published before it
            self.episode_pub.publish(episode_to_ros(world.episode, 'stopped',
                                                    world.episode_step, world.step - 1))
            self.get_logger().info(f'finished {self.steps} steps')
        else:
            self._publish()

    def on_move(self, msg) -> None:
        """Apply the motion command of the pending step; drop any other."""
        try:
            step, move, cells = move_from_ros(msg, self.max_cells)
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
            self.episode_pub.publish(episode_to_ros(episode, result.outcome,
                                                    result.episode_steps, step))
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
