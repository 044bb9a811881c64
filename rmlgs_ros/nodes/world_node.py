"""
The world simulator node: publishes each step's observation and state, applies the moves.

Step 0 goes out once every node of the step loop is discovered (the endpoint counts below).
After that each motion command for the pending step is applied, and the next step is published
once the trainer has recorded this one; a motion command for any other step is dropped. What
it applied (the move, where the robot and the light ended) goes out on ``applied``: the trainer
puts it in the step's record. The pending step is re-sent after ``resend_timeout`` seconds
without an answer, so a lost message never stalls the run. The LCS it waits for and takes motion
commands from are the run's (``experiment.architecture``: LCS-C, LCS-1 and LCS-2, or the flat LCS
alone).

Its journal entry of a step (written once the move is applied) holds the state after it, and
also the step's own messages (the state and observation it sent, what it applied): a world
restarted from it waits, like the one that died, for the trainer to record that step, and sends
it again until then. So a trainer that died too (before recording it) gets the step again; a
world that resumed at the next step would wait for a record of a step that nobody sends again.
The entry holds the recorders' grants too: a restarted world may run as far as they had allowed
before any grant reaches it again.
"""

from __future__ import annotations

import time

from rmlgs_ros import contract as c
from rmlgs_ros.conversions import (applied_to_ros, bits_to_ros, episode_to_ros, grant_from_ros,
                                   move_from_ros, state_to_ros, step_done_from_ros)
from rmlgs_ros.core.files import has_checkpoint, Journal
from rmlgs_ros.core.record import applied_fields
from rmlgs_ros.core.roles import MOVERS, Options, stream_seed
from rmlgs_ros.core.world import World
from rmlgs_ros.nodes.base import refuse_behind, resume_journal, RmlgsNode, run, WARN_PERIOD
from rmlgs_ros.nodes.config import MAX_CELLS
from rmlgs_ros.nodes.graph import names_in_namespace
from std_msgs.msg import UInt32MultiArray

WAIT_LOG_PERIOD = 3.0  # seconds between the lines saying what step 0 still waits for


def _endpoints(recorders: int, options=Options()):
    """Return the (count function, topic, at least) that make the step loop ready."""
    # The world's messages: every LCS, the trainer and the recorders (the supervisor's monitor
    # checks the records by them); step_done: the world itself and the LCS.
    names = options.lcs_names
    heard = len(names) + 1 + recorders
    subs = [(c.OBSERVATION, heard), (c.WORLD_STATE, 2 + recorders), (c.APPLIED, heard),
            (c.EPISODE, 1), (c.STEP_RECORD, recorders), (c.STEP_DONE, 1 + len(names))]
    for lcs in names:
        subs += [(c.lcs_topic(lcs, 'action'), 1)]
        if lcs in MOVERS:
            subs.append((c.lcs_topic(lcs, 'input'), 1))
        if not (lcs == 'lcs_c' and options.credit == 'bucket_brigade'):
            subs.append((c.lcs_topic(lcs, 'reward'), 1))
    pubs = [(c.lcs_topic(lcs, 'cmd_move'), 1) for lcs in options.movers]
    if options.credit == 'bucket_brigade':  # LCS-C and the trainer hear LCS-1's and LCS-2's
        subs.append((c.PAYMENT, 2))
        pubs.append((c.PAYMENT, len(MOVERS)))
    return [('count_subscribers', t, n) for t, n in subs] + \
        [('count_publishers', t, n) for t, n in pubs]


class WorldNode(RmlgsNode):
    """The RMLGS world as a node."""

    def __init__(self, **kwargs):
        super().__init__('world', **kwargs)  # its parameters are all read-only
        config = self.config
        self.world = World(config['world'], stream_seed(config[''].seed, 'world'))
        path = config['checkpoint'].path
        applied = None  # resumed: the step it had applied (its messages), until it is recorded
        self._grants, self._granters = {}, 0  # reader -> the highest step it allowed; publishers
        if config['checkpoint'].resume and path and has_checkpoint(path):
            applied = self._resume(path)
        self.journal = Journal(path) if path else None
        self.started = False
        self.done = False
        self.resends = 0
        self._sent_at = 0.0
        self._endpoints = _endpoints(config[''].recorders, config['experiment'])
        self._awaiting = 'move'   # for the pending step: its 'move', then its 'record'
        self._sent = ()           # the messages of the pending step, re-sent on a timeout
        self._sent_step = self.world.step
        self._done_step = None    # the step the trainer last said was recorded (step_done)
        self.obs_pub = c.advertise(self, c.OBSERVATION)
        self.state_pub = c.advertise(self, c.WORLD_STATE)
        self.episode_pub = c.advertise(self, c.EPISODE)
        self.applied_pub = c.advertise(self, c.APPLIED)
        self._publish()  # step 0 (or the step it resumed at) goes out once all are discovered
        if applied is not None:
            self._resume_applied(*applied)
        for lcs in config['experiment'].movers:
            c.subscribe(self, c.lcs_topic(lcs, 'cmd_move'), self.on_move)
        c.subscribe(self, c.STEP_DONE, self.on_step_done)
        self.create_subscription(UInt32MultiArray, c.RECORDED, self.on_grant, c.GRANT_QOS)
        self._born = time.monotonic()
        self.create_timer(0.05, self._tick)

    def ready(self) -> bool:
        """Whether every endpoint of the step loop is discovered."""
        return all(getattr(self, count)(topic) >= n for count, topic, n in self._endpoints)

    def waiting_for(self) -> str:
        """Say which nodes and endpoints of the step loop are not discovered yet."""
        present = names_in_namespace(self)
        nodes = [n for n in ('trainer', *self.config['experiment'].lcs_names) if n not in present]
        ends = [f'{topic} {count[6:-1]} ({have} of {n})' for count, topic, n in self._endpoints
                if (have := getattr(self, count)(topic)) < n]
        return (f'nodes {", ".join(nodes)}; ' if nodes else '') + 'endpoints ' + ', '.join(ends)

    def on_grant(self, msg: UInt32MultiArray) -> None:
        """
        Note how far a recorder lets the world run (flow control, ``contract.RECORDED``).

        Only the readers it waits for count (``recorders``: 0 the monitor, 1 the bag), and a
        reader's window only grows: the step it allows is the highest it ever granted. So a
        forged grant (a small one, or one of a reader that is not there) neither holds the
        world back nor slows it; the readers' own grants only ever grow.
        """
        try:
            reader, allowed = grant_from_ros(msg)
        except ValueError as e:
            return self._drop(f'grant dropped: {e}')
        recorders = self.config[''].recorders
        if reader >= recorders:
            return self._drop(f'grant of reader {reader} dropped: the readers are 0 to '
                              f'{recorders - 1}')
        if allowed > self._grants.get(reader, -1):
            self._grants[reader] = allowed
            self._advance()

    def _held_back(self) -> bool:
        """Whether a recorder has not allowed the pending step yet."""
        expected = min(self._granters, self.config[''].recorders)  # a publisher: no reader more
        if not expected:
            return False
        allowed = min(self._grants.values()) if len(self._grants) >= expected else -1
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
                self.get_logger().info(f'all nodes discovered: step {self._sent_step} of env '
                                       f'type {self.world.config.env_type}')
                self._send()
        elif self._awaiting == 'record' and self._done_step == self._sent_step:
            if time.monotonic() - self._sent_at > WAIT_LOG_PERIOD:  # held back by a recorder
                self.get_logger().info(
                    f'step {self._sent_step + 1} waits for a recorder to allow it (grants '
                    f'{self._grants}, {self._granters} publisher(s) on {c.RECORDED})',
                    throttle_duration_sec=WAIT_LOG_PERIOD)
        elif time.monotonic() - self._sent_at > self.config[''].resend_timeout:
            self.resends += 1
            self.get_logger().warning(f'no {self._awaiting} for step {self._sent_step}: re-sent',
                                      throttle_duration_sec=WARN_PERIOD)
            self._send()

    def _publish(self) -> None:
        """Make the world's step the pending one; send it (once the step loop is discovered)."""
        world = self.world
        self._sent_step = world.step
        self._pre = world.state(), world.observation()
        # The observation first: LCS-C acts on it (the state goes to the trainer only).
        self._sent = ((self.obs_pub, bits_to_ros(world.step, self._pre[1])),
                      (self.state_pub, state_to_ros(world.step, self._pre[0])))
        self._awaiting = 'move'
        if self.started:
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
        if step == self._sent_step and self._awaiting == 'record':
            self._done_step = step
            self._advance()
        elif step >= self._sent_step:  # not a step it applied: a forgery or a stray, no effect
            self._drop(f'step_done for step {step} dropped: the pending step is '
                       f'{self._sent_step}, awaiting its {self._awaiting}')

    def _advance(self) -> None:
        """Go on to the next step once the pending one is applied, recorded and allowed."""
        if self.done or self._awaiting != 'record' or self._done_step != self._sent_step \
                or self._held_back():
            return
        steps = self.config[''].steps
        if steps and self.world.step >= steps:
            self.done = True
            world = self.world  # the last word: every ended episode was published before it
            self.episode_pub.publish(episode_to_ros(world.episode, 'stopped',
                                                    world.episode_step, world.step - 1))
            self.get_logger().info(f'finished {steps} steps')
        else:
            self._publish()

    def on_move(self, msg) -> None:
        """Apply the motion command of the pending step; drop any other."""
        try:
            step, move, cells = move_from_ros(msg, MAX_CELLS)
        except ValueError as e:
            return self._drop(f'motion command dropped: {e}')
        if not self.started or self.done or step != self.world.step \
                or self._awaiting != 'move':
            return self._drop(f'motion command for step {step} dropped: '
                              f'the pending step is {self.world.step}')
        episode = self.world.episode
        result = self.world.apply(move, cells)
        applied = applied_fields(move, cells, result.robot, result.light)
        if self.journal:  # the state after the step, and the step's messages to send again
            state, observation = self._pre
            self.journal.append({**self.world.snapshot(), 'sent': {
                'state': state, 'observation': observation, 'applied': applied},
                'grants': {str(r): a for r, a in self._grants.items()}})
        if result.outcome:
            self.episode_pub.publish(episode_to_ros(episode, result.outcome,
                                                    result.episode_steps, step))
        self._sent += ((self.applied_pub, applied_to_ros(step, applied)),)
        self.applied_pub.publish(self._sent[-1][1])
        self._awaiting = 'record'
        self._advance()

    def close(self) -> None:
        """Close the checkpoint journal."""
        if self.journal:
            self.journal.close()

    def _resume_applied(self, state: dict, observation: str, applied: dict) -> None:
        """Wait for the record of the step the journal says was applied, as before the restart."""
        step = self.world.step - 1
        self._sent_step, self._pre = step, (state, observation)
        self._sent = ((self.state_pub, state_to_ros(step, state)),
                      (self.obs_pub, bits_to_ros(step, observation)),
                      (self.applied_pub, applied_to_ros(step, applied)))
        self._awaiting = 'record'

    def _resume(self, path: str):
        """
        Go on from the newest whole state of the journal, or refuse to start.

        Return the messages of the step it had applied (``sent``: its state, its observation,
        what was applied), or None (a journal without them: it goes on at the next step).
        """
        def restore(snapshot: dict):
            self.world.restore(snapshot)
            return _sent_of(snapshot, self.world.step)
        states, sent = resume_journal(self, path, 2, restore)
        refuse_behind(self, self.world.step)
        self._grants = _grants_of(states[-1], self.config[''].recorders)
        self.get_logger().info(f'resumed from {path} at step {self.world.step}' + (
            f', waiting for the record of step {self.world.step - 1}' if sent else '') + (
            f', grants {self._grants}' if self._grants else ''))
        return sent


def _sent_of(snapshot: dict, step: int):
    """Return a journal entry's messages of the step before ``step``, checked; None if none."""
    sent = snapshot.get('sent')
    if sent is None or step < 1:
        return None
    try:
        state, observation, applied = sent['state'], sent['observation'], sent['applied']
        state_to_ros(step - 1, state), bits_to_ros(step - 1, observation)
        applied_to_ros(step - 1, applied)
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise ValueError(f'invalid world journal entry: {e!r:.80}') from None
    return state, observation, applied


def _grants_of(snapshot: dict, recorders: int) -> dict:
    """Return a journal entry's grants (reader -> the step it allowed); none if any is invalid."""
    grants = snapshot.get('grants')
    try:
        found = {int(r): a for r, a in grants.items()}
    except (AttributeError, TypeError, ValueError):
        return {}
    valid = all(0 <= r < recorders and isinstance(a, int) and not isinstance(a, bool) and a >= 0
                for r, a in found.items())
    return found if valid else {}


def main(args=None):
    """Run the world simulator."""
    return run(WorldNode, args)
