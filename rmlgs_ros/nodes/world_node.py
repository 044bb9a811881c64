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
import os
import time

from geometry_msgs.msg import PoseArray, TwistStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import ParameterException
from rmlgs_ros.contract import GRANT_QOS, RECORDED
from rmlgs_ros.core.files import Journal, read_journal
from rmlgs_ros.core.hierarchy import SPECS, stream_seed
from rmlgs_ros.core.protocol import bits_text, episode_text
from rmlgs_ros.core.world import World, WorldConfig
from rmlgs_ros.nodes.common import (ConfigError, declare_params, EPISODE, EVENT_QOS, LCS_NAMES,
                                    lcs_topic, msg_to_move, OBSERVATION, RECORD_QOS, RmlgsNode,
                                    run, state_to_msg, STEP_QOS, STEP_RECORD, WARN_PERIOD,
                                    WORLD_STATE)
from std_msgs.msg import String, UInt32MultiArray

PARAM_DOCS = {
    'env_type': 'environment type: 1 one robot, fixed start; 2 one robot, random start; '
                '3 three robots, fixed starts; 4 three robots, random starts',
    'width': 'grid width (cells)', 'height': 'grid height (cells)',
    'goal': 'goal cell [x, y]',
    'light_move_probability': 'probability that the light moves in a step',
    'emergency_distance': 'the emergency is heard when the light is this close to the goal',
    'robot_starts': 'fixed robot starts, flat [x0, y0, x1, y1, x2, y2]',
}
NODE_DOCS = {
    'seed': "the run's seed (the world's random stream is derived from it)",
    'steps': 'steps to run (0: no limit)',
    'resend_timeout': 'seconds without an answer before the pending step is re-sent',
    'recorders': 'subscribers of step_record to wait for before step 0 (the supervisor: 1)',
    'checkpoint.path': 'journal the world is saved to after each step (empty: none)',
    'checkpoint.resume': 'start from the checkpoint if there is one (after a crash)',
}
WAIT_LOG_PERIOD = 3.0  # seconds between the lines saying what step 0 still waits for
TO_ROS = {'goal': list, 'robot_starts': lambda starts: [v for cell in starts for v in cell]}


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
        try:
            values = declare_params(self, 'world', WorldConfig, PARAM_DOCS,
                                    read_only=tuple(PARAM_DOCS), to_ros=TO_ROS)
            for name, default in (('seed', 0), ('steps', 0), ('resend_timeout', 0.5),
                                  ('recorders', 0), ('checkpoint.path', ''),
                                  ('checkpoint.resume', False)):
                self.declare_parameter(name, default, ParameterDescriptor(
                    description=NODE_DOCS[name], read_only=True))
            starts = list(values['robot_starts'])
            values['robot_starts'] = tuple(zip(starts[::2], starts[1::2]))
            config = WorldConfig(**values)
            self.steps = self.get_parameter('steps').value
            self.resend_timeout = self.get_parameter('resend_timeout').value
            if self.steps < 0 or self.resend_timeout <= 0:
                raise ValueError('parameter steps must be >= 0 and resend_timeout > 0')
        except (ValueError, TypeError, ParameterException) as e:
            raise ConfigError(f'{self.get_name()}: {e}') from None
        self.world = World(config, stream_seed(self.get_parameter('seed').value, 'world'))
        path = self.get_parameter('checkpoint.path').value
        self.journal = Journal(path) if path else None
        if self.get_parameter('checkpoint.resume').value and path and os.path.exists(path):
            try:
                self.world.restore(read_journal(path)[-1])
                self.get_logger().info(f'resumed from {path} at step {self.world.step}')
            except ValueError as e:
                self.get_logger().error(f'checkpoint refused, starting fresh: {e}')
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
        self._grants, self._granters = {}, 0  # reader -> the last step it allows; how many
        self.create_subscription(UInt32MultiArray, RECORDED, self.on_grant, GRANT_QOS)
        self._born = time.monotonic()
        self.create_timer(0.05, self._tick)

    def ready(self) -> bool:
        """Whether every endpoint of the step loop is discovered."""
        return all(getattr(self, count)(topic) >= n for count, topic, n in self._endpoints)

    def waiting_for(self) -> str:
        """Say which nodes and endpoints of the step loop are not discovered yet."""
        ns = self.get_namespace()
        present = {n for n, node_ns in self.get_node_names_and_namespaces() if node_ns == ns}
        nodes = [n for n in ('trainer', *LCS_NAMES) if n not in present]
        ends = [f'{topic} {count[6:-1]} ({have} of {n})' for count, topic, n in self._endpoints
                if (have := getattr(self, count)(topic)) < n]
        return (f'nodes {", ".join(nodes)}; ' if nodes else '') + 'endpoints ' + ', '.join(ends)

    def on_grant(self, msg: UInt32MultiArray) -> None:
        """Note how far a recorder lets the world run (flow control, ``contract.RECORDED``)."""
        if len(msg.data) == 2:
            self._grants[int(msg.data[0])] = int(msg.data[1])
            self._advance()

    def _held_back(self) -> bool:
        """Whether a recorder has not allowed the pending step yet."""
        if not self._granters:
            return False
        allowed = min(self._grants.values()) if len(self._grants) >= self._granters else -1
        return self.world.step > allowed

    def _tick(self) -> None:
        self._granters = self.count_publishers(RECORDED)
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
                self._awaiting == 'record' and self.recorded >= self.world.step - 1):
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
        if self._awaiting != 'record' or self.recorded < self.world.step - 1 \
                or self._held_back():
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


def main(args=None):
    """Run the world simulator."""
    return run(WorldNode, args)
