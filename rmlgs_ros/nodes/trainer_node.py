"""
The trainer node: the reinforcement program, rewards and the performance measure.

For the pending step (the one after the last recorded) it gathers the observation, the world state
and what the world applied (``applied``: the move and where the robot and the light ended) from
the world, and the actions of LCS-C and of the LCS that LCS-C chose, judges each response,
publishes each reward to the LCS that earned it, and once the step is complete publishes
``step_record`` (JSON, for reports), ``step_done`` (the world goes on), ``performance`` (a line for
people) and ``performance_data`` (the same figures as labelled numbers). A message for any other
step changes nothing: an action repeated for a recorded step gets its reward again (resends
change nothing), anything else is dropped and counted. The world sends a step again when an
answer is missing, so a step_done may be lost: an observation of a recorded step (the world
waits for it), or the same one of the pending step again (an LCS waits for the last step_done),
has that step_done sent again. The episodes are the ones its records
end (``record.outcome_of``), counted as each step is recorded.

The run's instruments (``experiment.*``): the flat architecture's one LCS is judged by
``judge('flat', ...)`` and recorded by ``record.flat_record``; in the modular schedule's first
phase LCS-C does not respond and the step goes to the LCS its emergency bit names; with the
bucket brigade LCS-C gets no reward from here (LCS-1 or LCS-2 pays it, ``lcs_c/payment``, which
the record carries), and the acting LCS is rewarded for the whole step (``rewards_of``).
"""

from __future__ import annotations

import collections
import json
import time
from typing import Optional, Tuple

from rmlgs_ros import contract as c
from rmlgs_ros.conversions import (applied_from_ros, bits_from_ros, episode_from_ros,
                                   payment_from_ros, performance_to_ros, reward_to_ros,
                                   state_from_ros, step_done_to_ros)
from rmlgs_ros.core.files import has_checkpoint, Journal
from rmlgs_ros.core.record import check_applied, flat_record, make_record, outcome_of
from rmlgs_ros.core.reinforcement import (FLAT_MEASURES, judge, MEASURES, performance_line,
                                          ReinforcementProgram)
from rmlgs_ros.core.roles import FLAT, FLAT_SPECS, rewards_of, route, SPECS
from rmlgs_ros.core.world import active_robot, observation_of
from rmlgs_ros.nodes.base import refuse_behind, resume_journal, RmlgsNode, run
from rmlgs_ros.nodes.config import LcsParams
from rmlgs_ros.nodes.parameters import on_set
from std_msgs.msg import String

WINDOW = 16  # recorded steps whose rewards are kept, to answer resends
CANDIDATES = 4  # different states, observations, applied kept for the pending step (FIFO)
# A payment larger than this is refused, as LCS-C refuses it (its max_abs_reward, by default).
MAX_PAYMENT = LcsParams.for_role('lcs_c').max_abs_reward
AGAIN = 0.1  # seconds between two step_done sent again (the world re-sends every 0.5 s)
NEXT = 64  # messages of the step after the pending one kept (the newest)


def _keep(candidates: list, value) -> bool:
    """
    Keep ``value`` among a pending step's candidates; return whether it is new.

    At most ``CANDIDATES``: a new one replaces the oldest, so forged messages sent first cannot
    keep the world's own (re-sent after ``resend_timeout``) out.
    """
    if value in candidates:
        return False
    if len(candidates) >= CANDIDATES:
        candidates.pop(0)
    candidates.append(value)
    return True


class TrainerNode(RmlgsNode):
    """The reinforcement program as a node."""

    def __init__(self, **kwargs):
        super().__init__('trainer', **kwargs)
        config = self.config
        self.flat = config['experiment'].architecture == 'flat'
        self.program = ReinforcementProgram(config['trainer'],
                                            FLAT_MEASURES if self.flat else MEASURES)
        self.recorded = -1        # the last step recorded
        self._performed = -1      # the last step whose performance went out
        self._again_at = -AGAIN   # when a step_done was last sent again
        path = config['checkpoint'].path
        self.recent = []          # the last records, re-sent after a restart
        self.recent_steps = []    # and their steps (each one's step_done is re-sent too)
        history = ()
        if config['checkpoint'].resume and path and has_checkpoint(path):
            history = _resume(self, path)
        self.journal = Journal(path, keep=WINDOW, history=history) if path else None
        self._new_entry()
        self.answered = {}        # recorded step -> {lcs: reward message}, to answer resends
        names = config['experiment'].lcs_names
        self.reward_pubs = {n: c.advertise(self, c.lcs_topic(n, 'reward')) for n in names
                            if not (self.brigade and n == 'lcs_c')}  # LCS-C: paid by the others
        self.record_pub = c.advertise(self, c.STEP_RECORD)
        self.done_pub = c.advertise(self, c.STEP_DONE)
        for record in self.recent:  # the last ones again: one may have reached only some readers
            self.record_pub.publish(String(data=record))
        # Their step_done too, in order: a world restarted as well may wait for an older one.
        for step in sorted({s for s in self.recent_steps if s is not None} | {self.recorded}):
            if 0 <= step <= self.recorded:
                self.done_pub.publish(step_done_to_ros(step))
        self.performance_pub = c.advertise(self, c.PERFORMANCE)
        self.performance_data_pub = c.advertise(self, c.PERFORMANCE_DATA)
        c.subscribe(self, c.OBSERVATION, self.on_observation)
        c.subscribe(self, c.WORLD_STATE, self.on_state)
        c.subscribe(self, c.APPLIED, self.on_applied)
        c.subscribe(self, c.EPISODE, self.on_episode)
        for name in names:
            c.subscribe(self, c.lcs_topic(name, 'action'),
                        lambda msg, name=name: self.on_action(name, msg))
        if self.brigade:
            c.subscribe(self, c.PAYMENT, self.on_payment)
        self.add_on_set_parameters_callback(on_set(self.parameters, lambda config, names: None,
                                                   self._apply))

    def _apply(self, config: dict, names: set, _) -> None:
        """Apply a validated batch: the reward and the punishment (the period is read as used)."""
        self.program.config = config['trainer']

    def _new_entry(self) -> None:
        """Start gathering the pending step (the one after the last recorded)."""
        self.entry = {'states': [], 'observations': [], 'applied': [], 'actions': {},
                      'judged': {}, 'rewards': {}}
        self._next = collections.deque(maxlen=NEXT)  # what came for the step after it
        self._world_ahead = False  # the world was heard sending that step

    def _pending(self, step: int, what: str, again, world: bool = False) -> bool:
        """Whether ``step`` is pending; the next one's is kept (``again``), a later dropped."""
        if step == self.recorded + 1:
            return True
        # The world goes on early on a step_done forged for a step it applied: what comes for its
        # next step is kept, an LCS's only once the world was heard sending that step.
        if step == self.recorded + 2 and (world or self._world_ahead):
            self._world_ahead = True
            self._next.append(again)
        elif step > self.recorded:  # not a resend of a recorded step
            self._drop(f'{what} for step {step} dropped: the pending step is {self.recorded + 1}')
        return False

    def _received(self, msg, parse, what: str, again, world: bool = True):
        """Return the value ``parse(msg)`` gives for the pending step, else None."""
        try:
            step, value = parse(msg)
        except ValueError as e:
            return self._drop(f'{what} dropped: {e}')
        return value if self._pending(step, what, lambda: again(msg), world) else None

    def on_observation(self, msg) -> None:
        """Keep an observation of the pending step; answer a resend with its step_done again."""
        try:
            step, bits = bits_from_ros(msg, SPECS['lcs_c'].condition_bits)
        except ValueError as e:
            return self._drop(f'observation dropped: {e}')
        if step == self.recorded + 1 and _keep(self.entry['observations'], bits):
            return self._judge_all()
        if self.recorded - WINDOW < step <= self.recorded + 1:  # a step_done may be lost
            return self._done_again(min(step, self.recorded))
        self._pending(step, 'observation', lambda: self.on_observation(msg), world=True)

    def _done_again(self, step: int) -> None:
        """Send ``step``'s step_done again (at most every ``AGAIN`` seconds)."""
        if step >= 0 and time.monotonic() - self._again_at >= AGAIN:
            self._again_at = time.monotonic()
            self.done_pub.publish(step_done_to_ros(step))

    def on_state(self, msg) -> None:
        """Keep the world state of the pending step."""
        state = self._received(msg, state_from_ros, 'world state', self.on_state)
        if state is not None:
            state['active'] = active_robot(state['robots'], state['light'])
            state['observed'] = observation_of(state, self.config['world'].emergency_distance)
            if _keep(self.entry['states'], state):
                self._judge_all()

    def on_applied(self, msg) -> None:
        """Keep what the world applied in the pending step (the record carries it)."""
        applied = self._received(msg, applied_from_ros, 'applied', self.on_applied)
        if applied is not None and _keep(self.entry['applied'], applied):
            self._try_record()

    def on_episode(self, msg) -> None:
        """On the world's last word (the run stopped), publish the final figures."""
        # Episodes are counted from the records (outcome_of): a lost or forged one changes none.
        try:
            episode = episode_from_ros(msg)
        except ValueError as e:
            return self._drop(f'episode dropped: {e}')
        if episode['outcome'] == 'stopped' and self.recorded > self._performed:
            self._publish_performance(self.recorded)

    def on_action(self, name: str, msg) -> None:
        """Judge an action of the pending step; answer a repeat for a recorded one again."""
        try:
            step, bits = bits_from_ros(msg, {**SPECS, **FLAT_SPECS}[name].action_bits)
        except ValueError as e:
            return self._drop(f'{name} action dropped: {e}')
        if step <= self.recorded:
            reward = self.answered.get(step, {}).get(name)
            if reward is None and name not in self.reward_pubs:
                return None  # LCS-C asks again for its payment (the bucket brigade): not ours
            if reward is None:
                return self._drop(f'{name} action for step {step} dropped: not answered then')
            return self.reward_pubs[name].publish(reward)
        if not self._pending(step, f'{name} action', lambda: self.on_action(name, msg)):
            return
        entry = self.entry
        if name in entry['rewards'] and entry['actions'].get(name) == bits:
            return self.reward_pubs[name].publish(entry['rewards'][name])  # a resend
        entry['actions'][name] = bits  # the latest: a restarted LCS may answer anew
        entry['judged'].pop(name, None)
        self._judge_all()

    def on_payment(self, msg) -> None:
        """Keep what LCS-1 or LCS-2 paid LCS-C in the pending step (the bucket brigade)."""
        amount = self._received(msg, lambda m: payment_from_ros(m, MAX_PAYMENT), 'payment',
                                self.on_payment, world=False)
        if amount is not None:
            self.entry.setdefault('payment', amount)  # the first, as LCS-C takes it
            self._try_record()

    def _judge_all(self) -> None:
        observation = _observation(self.entry)
        if observation is None:
            return
        entry, step = self.entry, self.recorded + 1
        judged = entry['judged']
        for name in sorted(entry['actions'], key=lambda n: n != 'lcs_c'):  # LCS-C first
            if name in judged:
                continue
            ok = judge(name, observation, entry['actions'][name])
            if name not in self.reward_pubs:  # LCS-C with the bucket brigade: paid by the other
                judged[name] = ok
                continue
            if self.brigade:  # the acting LCS is rewarded for the whole step
                if 'lcs_c' not in judged:
                    continue
                reward = rewards_of('bucket_brigade', self.program, judged['lcs_c'], ok)[1]
            else:
                reward = self.program.reward_for(ok)
            judged[name] = ok
            entry['rewards'][name] = reward_to_ros(step, reward)
            self.reward_pubs[name].publish(entry['rewards'][name])
        self._try_record()

    def _try_record(self) -> None:
        entry, step = self.entry, self.recorded + 1
        judged, actions = entry['judged'], entry['actions']
        observation = entry.get('observation')
        if observation is None:
            return
        found = _applied(self.entry)
        if found is None:
            return
        state, applied, world_observation = found
        if world_observation != observation:
            # Judged on a forged state and observation that agree: judge the world's step
            # again (an LCS rewarded already keeps what it learnt; the record is the world's).
            entry['observation'] = world_observation
            entry['judged'].clear()
            return self._judge_all()
        if self.flat:
            if FLAT not in judged:
                return
            self.program.score_flat(judged[FLAT])
            record = flat_record(step, state, observation, actions[FLAT],
                                 self.program.reward_for(judged[FLAT]), applied)
        else:
            options = self.config['experiment']
            silent = options.pretraining(step)  # LCS-C does not respond
            decision = '' if silent else actions.get('lcs_c')
            if decision is None or not (silent or 'lcs_c' in judged):
                return
            lcs = route(observation[0] if silent else decision)
            if lcs not in judged or (self.brigade and 'payment' not in entry):
                return
            ok_switch = None if silent else judged['lcs_c']
            self.program.score(ok_switch, lcs, judged[lcs])
            rewards = rewards_of(options.credit, self.program, ok_switch, judged[lcs],
                                 entry.get('payment', 0.0))
            record = make_record(step, state, observation, decision, lcs, actions[lcs],
                                 rewards, (ok_switch is not False, judged[lcs]), applied)
        outcome = outcome_of(record)
        if outcome:
            self.program.episode_end(outcome)
        self.recorded = step
        text = json.dumps(record)
        self._save(text)  # before it is published: a record that went out is in the checkpoint
        self.answered[step] = entry['rewards']
        self.answered.pop(step - WINDOW, None)
        early = self._next
        self._new_entry()
        self.done_pub.publish(step_done_to_ros(step))
        self.record_pub.publish(String(data=text))
        if (step + 1) % self.config[''].performance_period == 0:
            self._publish_performance(step)
        for again in early:  # what came for the step now pending
            again()

    def _publish_performance(self, step: int) -> None:
        """Publish the figures after ``step``: the labelled numbers and the line for people."""
        summary = self.program.summary()
        self.performance_data_pub.publish(performance_to_ros(step, summary))
        self.performance_pub.publish(String(data=performance_line(step, summary)))
        self._performed = step

    def _save(self, record: str) -> None:
        """Journal the counters, and the record of the step (the last lines are the recent)."""
        if self.journal:
            self.journal.append({'recorded': self.recorded, 'record': record,
                                 'program': self.program.snapshot()})

    def close(self) -> None:
        """Close the checkpoint journal."""
        if self.journal:
            self.journal.close()


def _resume(node: TrainerNode, path: str) -> list:
    """Go on from the newest whole state of the journal; return the states read."""
    def restore(state: dict) -> None:
        node.program.restore(state['program'])
        node.recorded = int(state['recorded'])
    states, _ = resume_journal(node, path, WINDOW, restore)
    refuse_behind(node, node.recorded + 1)
    node.recent = [str(s['record']) for s in states if s.get('record')]
    node.recent_steps = [_step_of(r) for r in node.recent]
    node.get_logger().info(f'resumed from {path} after step {node.recorded}')
    return states


def _applied(entry: dict) -> Optional[Tuple[dict, dict, str]]:
    """
    Return the world's state of the pending step ``entry``, what it applied and its observation.

    The first state with an agreeing observation (``_agreeing``) and an applied message that can
    follow from it (``check_applied``), and of those observations the one judged already if it
    is one: a forged state may come with an agreeing observation, but the world's applied move
    fits only the world's state.
    """
    judged = entry.get('observation')
    for state in entry['states']:
        observations = _agreeing(entry, state)
        if not observations:
            continue
        robot = state['robots'][state['active']]
        for applied in entry['applied']:
            try:
                checked = check_applied(robot, state['light'], applied)
            except ValueError:
                continue
            return state, checked, judged if judged in observations else observations[0]
    return None


def _observation(entry: dict) -> Optional[str]:
    """
    Return the world's observation of the pending step ``entry``, once its state is known.

    The first one that agrees with a state received (``_agreeing``); a forged state with an
    agreeing observation is found out by the world's applied move (``_applied``).
    """
    if 'observation' not in entry:
        for state in entry['states']:
            observations = _agreeing(entry, state)
            if observations:
                entry['observation'] = observations[0]
                break
    return entry.get('observation')


def _agreeing(entry: dict, state: dict) -> list:
    """Return the step's observations that are the world's in ``state`` (emergency, direction)."""
    return [bits for bits in entry['observations'] if bits == state['observed']]


def _step_of(record: str) -> Optional[int]:
    """Return the step of a journalled record's text (None if it has none)."""
    try:
        step = json.loads(record)['step']
    except (ValueError, TypeError, KeyError):
        return None
    return step if isinstance(step, int) and not isinstance(step, bool) else None


def main(args=None):
    """Run the trainer."""
    return run(TrainerNode, args)
