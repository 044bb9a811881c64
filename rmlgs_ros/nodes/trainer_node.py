"""
The trainer node: the reinforcement program, rewards and the performance measure.

For each step it gathers the observation and world state from the world and the actions of LCS-C
and of the LCS that LCS-C chose, judges each response, publishes each reward to the LCS that earned
it, and once the step is complete publishes ``step_record`` (JSON) and ``performance``.
An action repeated for a judged step gets its reward again (resends change nothing).
"""

from __future__ import annotations

import json

from geometry_msgs.msg import PoseArray
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import ParameterException
from rmlgs_ros.core.hierarchy import make_record, route, SPECS
from rmlgs_ros.core.protocol import parse_bits, parse_episode, performance_text, reward_text
from rmlgs_ros.core.reinforcement import (move_correct, ReinforcementProgram, switch_correct,
                                          TrainerConfig)
from rmlgs_ros.core.world import active_robot
from rmlgs_ros.nodes.common import (ConfigError, declare_params, EPISODE, LCS_NAMES, lcs_topic,
                                    msg_to_state, OBSERVATION, PERFORMANCE, RECORD_QOS,
                                    RmlgsNode, run, STATUS_QOS, STEP_QOS, STEP_RECORD,
                                    WORLD_STATE)
from std_msgs.msg import String

PARAM_DOCS = {'reward': 'reinforcement of a correct response (> 0)',
              'punishment': 'reinforcement of a wrong response (< 0)',
              'block': 'responses per block of the last-block performance'}
WINDOW = 16  # steps kept for resends and late messages


class TrainerNode(RmlgsNode):
    """The reinforcement program as a node."""

    def __init__(self, **kwargs):
        super().__init__('trainer', **kwargs)
        try:
            values = declare_params(self, 'trainer', TrainerConfig, PARAM_DOCS,
                                    read_only=('block',))
            self.program = ReinforcementProgram(TrainerConfig(**values))
            self.declare_parameter('performance_period', 1, ParameterDescriptor(
                description='steps between performance messages'))
            self.period = self.get_parameter('performance_period').value
            if self.period < 1:
                raise ValueError('parameter performance_period must be >= 1')
        except (ValueError, TypeError, ParameterException) as e:
            raise ConfigError(f'{self.get_name()}: {e}') from None
        self.steps = {}           # step -> what is known of it
        self.recorded = -1        # the last step recorded
        self.reward_pubs = {n: self.create_publisher(String, lcs_topic(n, 'reward'), STEP_QOS)
                            for n in LCS_NAMES}
        self.record_pub = self.create_publisher(String, STEP_RECORD, RECORD_QOS)
        self.performance_pub = self.create_publisher(String, PERFORMANCE, STATUS_QOS)
        self.create_subscription(String, OBSERVATION, self.on_observation, STEP_QOS)
        self.create_subscription(PoseArray, WORLD_STATE, self.on_state, STEP_QOS)
        self.create_subscription(String, EPISODE, self.on_episode, STEP_QOS)
        for name in LCS_NAMES:
            self.create_subscription(String, lcs_topic(name, 'action'),
                                     lambda msg, name=name: self.on_action(name, msg), STEP_QOS)

    def _entry(self, step: int):
        if step <= self.recorded - WINDOW:
            return None
        return self.steps.setdefault(step, {'rewards': {}})

    def on_observation(self, msg: String) -> None:
        """Keep the observation of a step."""
        try:
            step, bits = parse_bits(msg.data, SPECS['lcs_c'].condition_bits)
        except ValueError as e:
            return self._drop(f'observation dropped: {e}')
        entry = self._entry(step)
        if entry is not None:
            entry.setdefault('observation', bits)
            self._judge(step, entry)

    def on_state(self, msg: PoseArray) -> None:
        """Keep the world state of a step."""
        try:
            step, state = msg_to_state(msg)
        except ValueError as e:
            return self._drop(f'world state dropped: {e}')
        entry = self._entry(step)
        if entry is not None:
            state['active'] = active_robot(state['robots'], state['light'])
            entry.setdefault('state', state)
            self._judge(step, entry)

    def on_episode(self, msg: String) -> None:
        """Count an ended episode."""
        try:
            self.program.episode_end(parse_episode(msg.data)['outcome'])
        except ValueError as e:
            self._drop(f'episode dropped: {e}')

    def on_action(self, name: str, msg: String) -> None:
        """Judge an action; answer a repeated one with its reward again."""
        try:
            step, bits = parse_bits(msg.data, SPECS[name].action_bits)
        except ValueError as e:
            return self._drop(f'{name} action dropped: {e}')
        entry = self._entry(step)
        if entry is None:
            return self._drop(f'{name} action for step {step} dropped: too old')
        if name in entry['rewards']:
            if entry['actions'][name] == bits:
                self._reward(name, step, entry['rewards'][name])
            return
        entry.setdefault('actions', {})[name] = bits
        self._judge(step, entry)

    def _judge(self, step: int, entry: dict) -> None:
        observation, actions = entry.get('observation'), entry.get('actions', {})
        if observation is None:
            return
        rewards = entry['rewards']
        decision = actions.get('lcs_c')
        if decision is not None and 'lcs_c' not in rewards:
            entry['ok_c'] = switch_correct(observation, decision)
            rewards['lcs_c'] = self.program.reward_for(entry['ok_c'])
            self._reward('lcs_c', step, rewards['lcs_c'])
        lcs = route(decision) if decision is not None else None
        if lcs in actions and lcs not in rewards:
            entry['ok_x'] = move_correct(observation[1:], actions[lcs])
            rewards[lcs] = self.program.reward_for(entry['ok_x'])
            self._reward(lcs, step, rewards[lcs])
        if lcs in rewards and 'state' in entry and step > self.recorded:
            self._record(step, entry, lcs)

    def _record(self, step: int, entry: dict, lcs: str) -> None:
        self.program.score(entry['ok_c'], lcs, entry['ok_x'])
        self.recorded = step
        record = make_record(step, entry['state'], entry['observation'], entry['actions']['lcs_c'],
                             lcs, entry['actions'][lcs],
                             (entry['rewards']['lcs_c'], entry['rewards'][lcs]),
                             (entry['ok_c'], entry['ok_x']))
        self.record_pub.publish(String(data=json.dumps(record)))
        if (step + 1) % self.period == 0:
            self.performance_pub.publish(
                String(data=performance_text(step, self.program.summary())))
        for old in [s for s in self.steps if s <= step - WINDOW]:
            del self.steps[old]

    def _reward(self, name: str, step: int, reward: float) -> None:
        self.reward_pubs[name].publish(String(data=reward_text(step, reward)))


def main(args=None):
    """Run the trainer."""
    return run(TrainerNode, args)
