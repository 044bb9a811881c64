"""
The trainer node: the reinforcement program, rewards and the performance measure.

For each step it gathers the observation and world state from the world and the actions of LCS-C
and of the LCS that LCS-C chose, judges each response, publishes each reward to the LCS that earned
it, and once the step is complete publishes ``step_record`` (JSON) and ``performance``.
An action repeated for a judged step gets its reward again (resends change nothing).
"""

from __future__ import annotations

import json
from typing import Optional

from geometry_msgs.msg import PoseArray
from rmlgs_ros.core.files import has_checkpoint, Journal, read_journal
from rmlgs_ros.core.hierarchy import make_record, route, SPECS
from rmlgs_ros.core.protocol import parse_bits, parse_episode, performance_text, reward_text
from rmlgs_ros.core.reinforcement import move_correct, ReinforcementProgram, switch_correct
from rmlgs_ros.core.world import active_robot
from rmlgs_ros.nodes.common import (ConfigError, EPISODE, EVENT_QOS, LCS_NAMES, lcs_topic,
                                    msg_to_state, OBSERVATION, on_set, Parameters, PERFORMANCE,
                                    RECORD_QOS, RmlgsNode, run, STATUS_QOS, STEP_QOS, STEP_RECORD,
                                    WORLD_STATE)
from rmlgs_ros.nodes.params import groups
from std_msgs.msg import String

WINDOW = 16  # steps kept for resends and late messages


class TrainerNode(RmlgsNode):
    """The reinforcement program as a node."""

    def __init__(self, **kwargs):
        super().__init__('trainer', **kwargs)
        self.parameters = Parameters(self, groups('trainer'))
        self.program = ReinforcementProgram(self.parameters.config['trainer'])
        self.period = self.parameters.config[''].performance_period
        self.steps = {}           # step -> what is known of it
        self.recorded = -1        # the last step recorded
        path = self.get_parameter('checkpoint.path').value
        self.recent = []          # the last records, re-sent after a restart
        history = ()
        if self.get_parameter('checkpoint.resume').value and path and has_checkpoint(path):
            history = self._resume(path)
        self.journal = Journal(path, keep=WINDOW, history=history) if path else None
        self.reward_pubs = {n: self.create_publisher(String, lcs_topic(n, 'reward'), STEP_QOS)
                            for n in LCS_NAMES}
        self.record_pub = self.create_publisher(String, STEP_RECORD, RECORD_QOS)
        for record in self.recent:  # the last ones again: one may have reached only some readers
            self.record_pub.publish(String(data=record))
        self.performance_pub = self.create_publisher(String, PERFORMANCE, STATUS_QOS)
        self.create_subscription(String, OBSERVATION, self.on_observation, STEP_QOS)
        self.create_subscription(PoseArray, WORLD_STATE, self.on_state, STEP_QOS)
        self.create_subscription(String, EPISODE, self.on_episode, EVENT_QOS)
        for name in LCS_NAMES:
            self.create_subscription(String, lcs_topic(name, 'action'),
                                     lambda msg, name=name: self.on_action(name, msg), STEP_QOS)
        self.add_on_set_parameters_callback(on_set(self.parameters, lambda config, names: None,
                                                   self._apply))

    def _apply(self, config: dict, names: set, _) -> None:
        """Apply a validated batch: the reward, the punishment, the performance period."""
        self.program.config = config['trainer']
        self.period = config[''].performance_period

    def _entry(self, step: int, what: str):
        """Return what is known of ``step``, or None (and drop) if it is outside the window."""
        if not self.recorded - WINDOW < step <= self.recorded + WINDOW:
            self._drop(f'{what} for step {step} dropped: expected steps near {self.recorded + 1}')
            return None
        return self.steps.setdefault(step, {'actions': {}, 'judged': set()})

    def on_observation(self, msg: String) -> None:
        """Keep the observation of a step; judge the actions that came before it."""
        try:
            step, bits = parse_bits(msg.data, SPECS['lcs_c'].condition_bits)
        except ValueError as e:
            return self._drop(f'observation dropped: {e}')
        entry = self._entry(step, 'observation')
        if entry is not None and 'observation' not in entry:
            entry['observation'] = bits
            for name in list(entry['actions']):
                self._judge(step, entry, name)

    def on_state(self, msg: PoseArray) -> None:
        """Keep the world state of a step."""
        try:
            step, state = msg_to_state(msg)
        except ValueError as e:
            return self._drop(f'world state dropped: {e}')
        entry = self._entry(step, 'world state')
        if entry is not None and 'state' not in entry:
            state['active'] = active_robot(state['robots'], state['light'])
            entry['state'] = state
            self._try_record(step, entry)

    def on_episode(self, msg: String) -> None:
        """Count an ended episode (the next one only: a repeat or a stray one is dropped)."""
        try:
            episode = parse_episode(msg.data)
        except ValueError as e:
            return self._drop(f'episode dropped: {e}')
        if episode['episode'] < self.program.episodes:
            return  # counted already (a restarted trainer is sent the recent ones again)
        if episode['episode'] > self.program.episodes:
            return self._drop(f'episode {episode["episode"]} dropped: the next is '
                              f'{self.program.episodes}')
        self.program.episode_end(episode['outcome'])
        self._save()

    def on_action(self, name: str, msg: String) -> None:
        """Judge an action and answer it with its reward (again, if it is repeated)."""
        try:
            step, bits = parse_bits(msg.data, SPECS[name].action_bits)
        except ValueError as e:
            return self._drop(f'{name} action dropped: {e}')
        entry = self._entry(step, f'{name} action')
        if entry is not None:
            entry['actions'][name] = bits  # the latest: a restarted LCS may answer anew
            entry['judged'].discard(name)
            self._judge(step, entry, name)

    def _judge(self, step: int, entry: dict, name: str) -> None:
        observation = entry.get('observation')
        if observation is None or name in entry['judged']:
            return
        bits = entry['actions'][name]
        if name == 'lcs_c':
            ok = switch_correct(observation, bits)
        else:
            ok = move_correct(observation[1:], bits)
        entry['judged'].add(name)
        entry.setdefault('ok', {})[name] = ok
        reward = self.program.reward_for(ok)
        entry.setdefault('rewards', {})[name] = reward
        self.reward_pubs[name].publish(String(data=reward_text(step, reward)))
        self._try_record(step, entry)

    def _try_record(self, step: int, entry: dict) -> None:
        decision = entry['actions'].get('lcs_c')
        lcs = route(decision) if decision is not None else None
        judged = entry['judged']
        if step <= self.recorded or 'state' not in entry or 'lcs_c' not in judged \
                or lcs not in judged:
            return
        ok, rewards = entry['ok'], entry['rewards']
        self.program.score(ok['lcs_c'], lcs, ok[lcs])
        self.recorded = step
        record = make_record(step, entry['state'], entry['observation'], decision, lcs,
                             entry['actions'][lcs], (rewards['lcs_c'], rewards[lcs]),
                             (ok['lcs_c'], ok[lcs]))
        text = json.dumps(record)
        self._save(text)  # before it is published: a record that went out is in the checkpoint
        self.record_pub.publish(String(data=text))
        if (step + 1) % self.period == 0:
            self.performance_pub.publish(
                String(data=performance_text(step, self.program.summary())))
        for old in [s for s in self.steps if s <= step - WINDOW]:
            del self.steps[old]

    def _save(self, record: Optional[str] = None) -> None:
        """Journal the counters, and the record of the step (the last lines are the recent)."""
        if self.journal:
            self.journal.append({'recorded': self.recorded, 'record': record,
                                 'program': self.program.snapshot()})

    def close(self) -> None:
        """Close the checkpoint journal."""
        if self.journal:
            self.journal.close()

    def _resume(self, path: str) -> list:
        """Go on from the newest whole state of the journal; return the states read."""
        try:
            states = read_journal(path, WINDOW)
        except ValueError as e:
            raise ConfigError(f'{self.get_name()}: parameter checkpoint.path: {e}: refusing to '
                              f'start fresh in the middle of a run') from None
        for i in range(len(states) - 1, -1, -1):
            try:
                self.program.restore(states[i]['program'])
                self.recorded = int(states[i]['recorded'])
            except (ValueError, KeyError, TypeError) as e:
                self.get_logger().error(f'checkpoint entry refused, trying the one before: {e}')
                continue
            states = states[:i + 1]
            self.recent = [str(s['record']) for s in states if s.get('record')]
            self.get_logger().info(f'resumed from {path} after step {self.recorded}')
            return states
        raise ConfigError(f'{self.get_name()}: parameter checkpoint.path: {path}: no valid '
                          f'state: refusing to start fresh in the middle of a run')


def main(args=None):
    """Run the trainer."""
    return run(TrainerNode, args)
