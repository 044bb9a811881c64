"""
The supervisor's own node: it checks and records every step and episode, and measures performance.

Every step record is checked (``check_record``: its fields, types and ranges, its consistency,
and that it follows the previous record) and only the record of the next step is taken; a
malformed, inconsistent, repeated or out-of-order record is refused and counted, never written,
and never stops the monitor. Episodes come from the world's typed ``episode`` messages, in order;
the world's last one (outcome ``stopped``) says that every ended episode has arrived, which makes
the summary's episode count exact. The trainer's figures come from ``performance_data``.
"""

import json
import time

from rclpy.node import Node
from rmlgs_ros import contract as c
from rmlgs_ros.conversions import episode_from_ros, performance_from_ros
from rmlgs_ros.core.record import check_record
from rmlgs_ros.core.reinforcement import MEASURES, ReinforcementProgram
from rmlgs_ros.report.writer import RunReport

WARN_PERIOD = 5.0


class Monitor(Node):
    """The supervisor's own node: it records every step and episode, and measures performance."""

    def __init__(self, report: RunReport, **kwargs):
        super().__init__('supervisor', **kwargs)
        self.report = report
        self.program = ReinforcementProgram()
        self.steps = 0
        self.live = None
        self.refused = 0          # records and episodes refused
        self.previous = None      # the last record taken
        self.world_stopped = None  # the world's last word: (episode, end_step)
        self.last_record_at = time.monotonic()
        self.first_perfect = dict.fromkeys(MEASURES)
        self.trainer_performance = None
        c.subscribe(self, c.STEP_RECORD, self.on_record)
        c.subscribe(self, c.EPISODE, self.on_episode)
        c.subscribe(self, c.PERFORMANCE_DATA, self.on_performance)

    def _refuse(self, why: str) -> None:
        self.refused += 1
        self.get_logger().warning(why, throttle_duration_sec=WARN_PERIOD)

    def on_performance(self, msg) -> None:
        """Keep the trainer's latest figures."""
        try:
            self.trainer_performance = performance_from_ros(msg)
        except ValueError as e:
            self._refuse(f'performance_data refused: {e}')

    def on_record(self, msg) -> None:
        """Take the record of the next step, if it is whole and consistent; refuse any other."""
        try:
            record = json.loads(msg.data)
            step = record['step'] if isinstance(record, dict) else None
            if type(step) is int and 0 <= step < self.steps:
                return  # a repeat (a restarted trainer sends its last records again)
            if type(step) is int and step > self.steps:
                return self._refuse(f'step record for step {step} refused: the next is '
                                    f'{self.steps}')
            check_record(record, self.previous)
        except (ValueError, TypeError, KeyError, RecursionError) as e:
            return self._refuse(f'step record refused: {e}'[:300])
        self._log(record)

    def _log(self, record: dict) -> None:
        self.report.step(record)
        if self.live:
            self.live.update(record)
        self.program.score(record['lcs_c_correct'], record['lcs'], record['lcs_correct'])
        for name, p in self.program.performance.items():
            if self.first_perfect[name] is None and p.last_block == 1.0:
                self.first_perfect[name] = self.steps
        self.previous = record
        self.steps += 1
        self.last_record_at = time.monotonic()

    def on_episode(self, msg) -> None:
        """Log an ended episode (the next one only); note the world's last word."""
        try:
            episode = episode_from_ros(msg)
        except ValueError as e:
            return self._refuse(f'episode refused: {e}')
        if episode['episode'] != self.program.episodes:
            if episode['episode'] > self.program.episodes:
                self._refuse(f'episode {episode["episode"]} refused: the next is '
                             f'{self.program.episodes}')
            return
        if episode['outcome'] == 'stopped':
            self.world_stopped = (episode['episode'], episode['end_step'])
            return
        self.report.episode(episode)
        if self.live:
            self.live.episode_end(episode['end_step'])
        self.program.episode_end(episode['outcome'])

    def drained(self, steps: int) -> bool:
        """Whether all of a run of ``steps`` steps arrived: records, episodes, figures."""
        return self.steps >= steps and self.world_stopped is not None \
            and self.trainer_performance is not None \
            and self.trainer_performance['step'] >= steps - 1
