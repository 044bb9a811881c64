"""
The trainer node: the reinforcement program, rewards and the performance measure.

For the pending step (the one after the last recorded) it gathers the observation and world state
from the world and the actions of LCS-C and of the LCS that LCS-C chose, judges each response,
publishes each reward to the LCS that earned it, and once the step is complete publishes
``step_record`` (JSON, for reports), ``step_done`` (the world goes on), ``performance`` (a line for
people) and ``performance_data`` (the same figures as labelled numbers). A message for any other
step changes nothing: an action repeated for a recorded step gets its reward again (resends
change nothing), anything else is dropped and counted.
"""

from __future__ import annotations

import json
from typing import Optional

from rmlgs_ros import contract as c
from rmlgs_ros.conversions import (bits_from_ros, episode_from_ros, performance_line,
                                   performance_to_ros, reward_to_ros, state_from_ros,
                                   step_done_to_ros)
from rmlgs_ros.core.files import has_checkpoint, Journal, read_journal
from rmlgs_ros.core.hierarchy import route, SPECS
from rmlgs_ros.core.record import make_record
from rmlgs_ros.core.reinforcement import judge, ReinforcementProgram
from rmlgs_ros.core.world import active_robot, sense
from rmlgs_ros.nodes.common import ConfigError, on_set, Parameters, RmlgsNode, run
from rmlgs_ros.nodes.params import groups
from std_msgs.msg import String

WINDOW = 16  # recorded steps whose rewards are kept, to answer resends
CANDIDATES = 4  # different observations kept for the pending step (one is the world's)


class TrainerNode(RmlgsNode):
    """The reinforcement program as a node."""

    def __init__(self, **kwargs):
        super().__init__('trainer', **kwargs)
        self.parameters = Parameters(self, groups('trainer'))
        self.program = ReinforcementProgram(self.parameters.config['trainer'])
        self.period = self.parameters.config[''].performance_period
        self.recorded = -1        # the last step recorded
        path = self.get_parameter('checkpoint.path').value
        self.recent = []          # the last records, re-sent after a restart
        history = ()
        if self.get_parameter('checkpoint.resume').value and path and has_checkpoint(path):
            history = self._resume(path)
        self.journal = Journal(path, keep=WINDOW, history=history) if path else None
        self._new_entry()
        self.answered = {}        # recorded step -> {lcs: reward message}, to answer resends
        self.reward_pubs = {n: c.advertise(self, c.lcs_topic(n, 'reward')) for n in SPECS}
        self.record_pub = c.advertise(self, c.STEP_RECORD)
        self.done_pub = c.advertise(self, c.STEP_DONE)
        for record in self.recent:  # the last ones again: one may have reached only some readers
            self.record_pub.publish(String(data=record))
        if self.recorded >= 0:
            self.done_pub.publish(step_done_to_ros(self.recorded))
        self.performance_pub = c.advertise(self, c.PERFORMANCE)
        self.performance_data_pub = c.advertise(self, c.PERFORMANCE_DATA)
        c.subscribe(self, c.OBSERVATION, self.on_observation)
        c.subscribe(self, c.WORLD_STATE, self.on_state)
        c.subscribe(self, c.EPISODE, self.on_episode)
        for name in SPECS:
            c.subscribe(self, c.lcs_topic(name, 'action'),
                        lambda msg, name=name: self.on_action(name, msg))
        self.add_on_set_parameters_callback(on_set(self.parameters, lambda config, names: None,
                                                   self._apply))

    def _apply(self, config: dict, names: set, _) -> None:
        """Apply a validated batch: the reward, the punishment, the performance period."""
        self.program.config = config['trainer']
        self.period = config[''].performance_period

    def _new_entry(self) -> None:
        """Start gathering the pending step (the one after the last recorded)."""
        self.entry = {'observations': [], 'actions': {}, 'judged': {}, 'rewards': {}}

    def _pending(self, step: int, what: str) -> bool:
        """Whether ``step`` is the pending one; a message for any other is dropped, counted."""
        if step == self.recorded + 1:
            return True
        self._drop(f'{what} for step {step} dropped: the pending step is {self.recorded + 1}')
        return False

    def on_observation(self, msg) -> None:
        """Keep an observation of the pending step; judge the actions that came before it."""
        try:
            step, bits = bits_from_ros(msg, SPECS['lcs_c'].condition_bits)
        except ValueError as e:
            return self._drop(f'observation dropped: {e}')
        if step <= self.recorded:
            return  # a resend of a recorded step: nothing to do
        if not self._pending(step, 'observation'):
            return
        candidates = self.entry['observations']
        if bits not in candidates and len(candidates) < CANDIDATES:
            candidates.append(bits)
            self._judge_all()

    def on_state(self, msg) -> None:
        """Keep the world state of the pending step."""
        try:
            step, state = state_from_ros(msg)
        except ValueError as e:
            return self._drop(f'world state dropped: {e}')
        if step <= self.recorded:
            return
        if not self._pending(step, 'world state') or 'state' in self.entry:
            return
        state['active'] = active_robot(state['robots'], state['light'])
        self.entry['state'] = state
        self._judge_all()

    def _observation(self) -> Optional[str]:
        """
        Return the world's observation of the pending step, once its state is known.

        The world's state is the reference: of the observations received for the step, the one
        whose direction is the light's direction from the active robot in that state.
        """
        entry = self.entry
        if 'observation' not in entry and 'state' in entry:
            state = entry['state']
            direction = sense(state['robots'][state['active']], state['light'])
            for bits in entry['observations']:
                if bits[1:] == direction:
                    entry['observation'] = bits
                    break
        return entry.get('observation')

    def on_episode(self, msg) -> None:
        """Count an ended episode (the next one only: a repeat or a stray one is dropped)."""
        try:
            episode = episode_from_ros(msg)
        except ValueError as e:
            return self._drop(f'episode dropped: {e}')
        if episode['outcome'] not in ('goal', 'caught'):
            return  # the world's last word: the run stopped in this episode
        if episode['episode'] < self.program.episodes:
            return  # counted already (a restarted trainer is sent the recent ones again)
        if episode['episode'] > self.program.episodes or episode['end_step'] > self.recorded + 1:
            return self._drop(f'episode {episode["episode"]} dropped: the next is '
                              f'{self.program.episodes}, ending by step {self.recorded + 1}')
        self.program.episode_end(episode['outcome'])
        self._save()

    def on_action(self, name: str, msg) -> None:
        """Judge an action of the pending step; answer a repeat for a recorded one again."""
        try:
            step, bits = bits_from_ros(msg, SPECS[name].action_bits)
        except ValueError as e:
            return self._drop(f'{name} action dropped: {e}')
        if step <= self.recorded:
            reward = self.answered.get(step, {}).get(name)
            if reward is None:
                return self._drop(f'{name} action for step {step} dropped: not answered then')
            return self.reward_pubs[name].publish(reward)
        if not self._pending(step, f'{name} action'):
            return
        entry = self.entry
        if name in entry['rewards'] and entry['actions'].get(name) == bits:
            return self.reward_pubs[name].publish(entry['rewards'][name])  # a resend
        entry['actions'][name] = bits  # the latest: a restarted LCS may answer anew
        entry['judged'].pop(name, None)
        self._judge_all()

    def _judge_all(self) -> None:
        observation = self._observation()
        if observation is None:
            return
        entry, step = self.entry, self.recorded + 1
        for name, bits in entry['actions'].items():
            if name in entry['judged']:
                continue
            ok = judge(name, observation, bits)
            entry['judged'][name] = ok
            entry['rewards'][name] = reward_to_ros(step, self.program.reward_for(ok))
            self.reward_pubs[name].publish(entry['rewards'][name])
        self._try_record()

    def _try_record(self) -> None:
        entry, step = self.entry, self.recorded + 1
        decision = entry['actions'].get('lcs_c')
        judged = entry['judged']
        if decision is None or 'lcs_c' not in judged:
            return
        lcs = route(decision)
        if lcs not in judged:
            return
        ok = judged['lcs_c'], judged[lcs]
        self.program.score(ok[0], lcs, ok[1])
        self.recorded = step
        rewards = tuple(self.program.reward_for(v) for v in ok)
        record = make_record(step, entry['state'], entry['observation'], decision, lcs,
                             entry['actions'][lcs], rewards, ok)
        text = json.dumps(record)
        self._save(text)  # before it is published: a record that went out is in the checkpoint
        self.answered[step] = entry['rewards']
        self.answered.pop(step - WINDOW, None)
        self._new_entry()
        self.done_pub.publish(step_done_to_ros(step))
        self.record_pub.publish(String(data=text))
        if (step + 1) % self.period == 0:
            summary = self.program.summary()
            self.performance_data_pub.publish(performance_to_ros(step, summary))
            self.performance_pub.publish(String(data=performance_line(step, summary)))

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
