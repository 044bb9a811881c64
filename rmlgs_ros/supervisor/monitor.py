"""
The supervisor's own node: it checks and records every step and episode, and measures performance.

Every step record is checked (``check_record``) and only the next step's is taken, once the
world's own messages of that step are heard and it is made of them (``WorldSteps``); whole ones
of the next ``AHEAD`` steps (as far as the grant lets the world run) wait for their turn; any
other is refused and counted, never written, and never stops the monitor. A record lost is asked
for again: a new subscription gets the trainer's last records, which the topic keeps for a late
subscriber. A record whose parts disagree (``disagreements``) is counted and written as it is.
The episodes are the ones the records end, exact even if an ``episode`` message is lost.
"""

import copy
import json
import time

from rclpy.node import Node
from rclpy.task import Future
from rmlgs_ros import contract as c
from rmlgs_ros.conversions import (applied_from_ros, bits_from_ros, performance_from_ros,
                                   population_from_ros, state_from_ros)
from rmlgs_ros.core.record import check_record, disagreements, Episodes, WorldSteps
from rmlgs_ros.core.reinforcement import FLAT_MEASURES, MEASURES, ReinforcementProgram
from rmlgs_ros.core.roles import Options
from rmlgs_ros.nodes.base import WARN_PERIOD
from rmlgs_ros.report.writer import RunReport
from rmlgs_ros.supervisor.grants import GRANT_EVERY, GRANT_WINDOW

ASK_AGAIN = 1.0  # seconds between two subscriptions to the records, when one is missing
WORLD_DEPTH = 1000  # the world's messages its readers keep: the steps the world may run ahead
AHEAD = GRANT_WINDOW + GRANT_EVERY  # steps past the next whose records wait for their turn
RECORD_DEPTH = 10_000  # records the monitor's subscription keeps while it is busy (a flood)


def _keep(records: list, record) -> None:
    """Keep ``record`` among a step's candidates: at most four, a new one replacing the oldest."""
    if record not in records:
        records.append(record)
        del records[:-WorldSteps.CANDIDATES]


def _state(msg) -> tuple:
    step, state = state_from_ros(msg)
    return step, {'goal': list(state['goal']), 'light': list(state['light']),
                  'robots': [list(r) for r in state['robots']]}


# The world's messages a record is made of: (topic, kind, parse).
WORLD = ((c.OBSERVATION, 'observation', lambda msg: bits_from_ros(msg, 5)),
         (c.WORLD_STATE, 'state', _state), (c.APPLIED, 'applied', applied_from_ros))


class Monitor(Node):
    """The supervisor's own node: it records every step and episode, and measures performance."""

    def __init__(self, report: RunReport, options: Options = Options(), **kwargs):
        super().__init__('supervisor', **kwargs)
        self.report = report
        self.options = options
        self.flat = options.architecture == 'flat'
        self.program = ReinforcementProgram(measures=FLAT_MEASURES if self.flat else MEASURES)
        self.steps = 0
        self.live = None
        self.refused = 0          # messages refused
        self.disagreements = 0    # records whose parts disagree (written as they are)
        self.refused_records = 0   # records refused: not made of the world's messages of the step
        self.world = WorldSteps(WORLD_DEPTH)
        self._held = []           # records of the next step, until the world's messages come
        self._ahead = {}          # step -> records of the steps after it, until their turn
        self.previous = None      # the last record taken
        self.episodes = Episodes()  # the episodes the records end
        self.last_record_at = time.monotonic()
        self.first_perfect = dict.fromkeys(self.program.performance)
        self.trainer_performance = None
        self.sampled = {}  # lcs -> the cycle of its last population sample taken
        self.cycles = dict.fromkeys(options.lcs_names, 0)  # each LCS's cycles, from the records
        self._news = Future()     # done once a message was taken (the supervisor looks again)
        self._records = self._subscribe(c.STEP_RECORD, self.on_record, RECORD_DEPTH)
        for topic, kind, parse in WORLD:
            self._subscribe(topic, lambda m, k=kind, p=parse: self.on_world(k, p, m), WORLD_DEPTH)
        self._asked_at = time.monotonic()
        self.create_timer(ASK_AGAIN / 2, self._ask_again)
        c.subscribe(self, c.PERFORMANCE_DATA, self.on_performance)
        for lcs in options.lcs_names:
            c.subscribe(self, c.lcs_topic(lcs, 'population'),
                        lambda msg, lcs=lcs: self.on_population(lcs, msg))

    def news(self) -> Future:
        """Return a future that is done once the monitor takes a record or figures."""
        if self._news.done():
            self._news = Future()
        return self._news

    def _taken(self) -> None:
        if not self._news.done():
            self._news.set_result(self.steps)

    def _refuse(self, why: str) -> None:
        self.refused += 1
        self.get_logger().warning(why, throttle_duration_sec=WARN_PERIOD)

    def on_performance(self, msg) -> None:
        """Keep the trainer's latest figures."""
        try:
            self.trainer_performance = performance_from_ros(msg)
        except ValueError as e:
            return self._refuse(f'performance_data refused: {e}')
        self._taken()

    def on_record(self, msg) -> None:
        """Take the record of the next step, if it is whole and consistent; refuse any other."""
        try:
            record = json.loads(msg.data)
            step = record['step'] if isinstance(record, dict) else None
            if type(step) is int and 0 <= step < self.steps:
                return  # a repeat (a restarted trainer sends its last records again)
            if type(step) is int and self.steps < step <= self.steps + AHEAD:  # whole: bounded
                return _keep(self._ahead.setdefault(step, []), check_record(record, None,
                                                                            self.options))
            if type(step) is int and step > self.steps:
                return self._refuse(f'step record for step {step} refused: the next is '
                                    f'{self.steps}')
        except (ValueError, TypeError, KeyError, RecursionError) as e:
            return self._refuse(f'step record refused: {e}'[:300])
        self._consider(record)

    def _consider(self, record) -> None:
        """Hold a record of the next step if it is whole and consistent; refuse it if not."""
        try:
            check_record(record, self.previous, self.options)
        except (ValueError, TypeError, KeyError, RecursionError) as e:
            return self._refuse(f'step record refused: {e}'[:300])
        _keep(self._held, record)
        self._take_held()

    def on_world(self, kind: str, parse, msg) -> None:
        """Keep one of the world's messages: a record of its step must be made of them."""
        try:
            step, value = parse(msg)
        except ValueError as e:
            return self._refuse(f'{kind} refused: {e}')
        self.world.add(step, kind, value)
        self._take_held()

    def _take_held(self) -> None:
        """Take the held record that is the world's, once the world's messages are in."""
        for record in list(self._held):
            verdict = self.world.verdict(record)
            if verdict:
                self._held.remove(record)
                self.refused_records += 1
                self._refuse(f'step record for step {record["step"]} refused: {verdict}')
            elif verdict is not None:
                self._held = []
                self._log(record)
                for later in self._ahead.pop(self.steps, []):
                    self._consider(later)
                return None

    def _ask_again(self) -> None:
        """
        Subscribe again to the records when one is missing (later ones came), or none came.

        The record topic keeps the trainer's last records for a late subscriber: a new
        subscription gets them again, the one lost (a flood, the middleware) among them.
        """
        now = time.monotonic()
        waited = now - self.last_record_at
        missing = waited > ASK_AGAIN and any(self._ahead.values())  # later ones came
        if (missing or (self.steps and waited > 2 * ASK_AGAIN)) \
                and now - self._asked_at >= ASK_AGAIN:
            self._asked_at = now
            self.destroy_subscription(self._records)
            self._records = self._subscribe(c.STEP_RECORD, self.on_record, RECORD_DEPTH)

    def _subscribe(self, topic: str, callback, depth: int):
        """Subscribe to contract topic ``topic`` keeping ``depth`` messages."""
        qos = copy.copy(c.TOPICS[topic][1])
        qos.depth = depth
        return self.create_subscription(c.TOPICS[topic][0], topic, callback, qos)

    def _log(self, record: dict) -> None:
        found = disagreements(record, self.previous)
        if found:
            self.disagreements += len(found)
            self.get_logger().warning('; '.join(found), throttle_duration_sec=WARN_PERIOD)
        self.report.step(record)
        if self.live:
            self.live.update(record)
        if self.flat:
            self.program.score_flat(record['lcs_correct'])
        else:
            silent = record['lcs_c_action'] == ''  # the modular schedule's first phase
            self.program.score(None if silent else record['lcs_c_correct'], record['lcs'],
                               record['lcs_correct'])
            self.cycles['lcs_c'] += not silent
        self.cycles[record['lcs']] += 1
        episode = self.episodes.note(record)
        if episode:
            self.report.episode(episode)
            if self.live:
                self.live.episode_end(episode['end_step'])
            self.program.episode_end(episode['outcome'])
        for name, p in self.program.performance.items():
            if self.first_perfect[name] is None and p.last_block == 1.0:
                self.first_perfect[name] = self.steps
        self.previous = record
        self.steps += 1
        self.last_record_at = time.monotonic()
        self._taken()

    def on_population(self, lcs: str, msg) -> None:
        """Write an LCS's next population sample; refuse a malformed one, skip a repeat."""
        try:
            row = population_from_ros(msg, lcs)
        except ValueError as e:
            return self._refuse(f'{lcs} population refused: {e}')
        if row['cycle'] <= self.sampled.get(lcs, 0):
            return  # a repeat (a restarted LCS samples again the cycles after its checkpoint)
        self.sampled[lcs] = row['cycle']
        self.report.population(row)

    def drained(self, steps: int, populations: bool = True) -> bool:
        """
        Whether all of a run of ``steps`` steps arrived: the records, the trainer's figures.

        With ``populations``, each LCS's last population sample due (by its cycles) too.
        """
        period = self.options.population_period
        return self.steps >= steps and self.trainer_performance is not None \
            and self.trainer_performance['step'] >= steps - 1 and (not populations or all(
                self.sampled.get(lcs, 0) >= n - n % period for lcs, n in self.cycles.items()))
