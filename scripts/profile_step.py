#!/usr/bin/env python3
"""
Where a step's CPU time goes: the supervisor with ``--in-process``, every callback timed.

The callbacks, publishes, engine calls, conversions, JSON, journals, record checks and report
rows are timed in thread CPU time, each exclusive of the others it calls; the executor's own
work is what no callback accounts for. A wrapped call costs about a microsecond more.

  scripts/profile_step.py [--steps 2000] [supervisor arguments ...]
"""

import argparse
import collections
import glob
import json
import os
import sys
import tempfile
import time


class Timer:
    """Exclusive thread CPU time of wrapped functions, by label."""

    def __init__(self):
        self.seconds = collections.Counter()
        self.calls = collections.Counter()
        self._stack = []

    def wrap(self, label: str, function):
        """Return ``function`` timed under ``label``."""
        def timed(*args, **kwargs):
            self._stack.append(0.0)
            began = time.thread_time()
            try:
                return function(*args, **kwargs)
            finally:
                spent = time.thread_time() - began
                inner = self._stack.pop()
                self.seconds[label] += spent - inner
                self.calls[label] += 1
                if self._stack:
                    self._stack[-1] += spent
        return timed

    def patch(self, owner, name: str, label: str) -> None:
        """Replace ``owner.name`` by its timed version."""
        setattr(owner, name, self.wrap(label, getattr(owner, name)))


def instrument(timer: Timer) -> None:
    """Wrap what a step calls, before the nodes are imported (they import names directly)."""
    import rclpy.node
    import rclpy.publisher
    from rmlgs_ros import conversions
    from rmlgs_ros.core import classifier, files, record, reinforcement
    from rmlgs_ros.report import writer
    from rmlgs_ros.supervisor import monitor

    create_subscription = rclpy.node.Node.create_subscription

    def subscribe(node, msg_type, topic, callback, *args, **kwargs):
        label = f'callback {node.get_name()} {topic}'
        return create_subscription(node, msg_type, topic, timer.wrap(label, callback), *args,
                                   **kwargs)
    rclpy.node.Node.create_subscription = subscribe
    timer.patch(rclpy.publisher.Publisher, 'publish', 'publish')
    for name in ('act', 'reinforce', 'post', 'save'):
        timer.patch(classifier.ClassifierSystem, name, f'engine {name}')
    for name in dir(conversions):
        if name.endswith(('_to_ros', '_from_ros')):
            timer.patch(conversions, name, f'conversion {name}')
    timer.patch(reinforcement, 'performance_line', 'conversion performance_line')
    for name in ('dumps', 'loads'):
        timer.patch(json, name, f'json.{name}')
    timer.patch(files.Journal, 'append', 'Journal.append')
    timer.patch(record, 'check_record', 'check_record')
    monitor.check_record = record.check_record
    timer.patch(writer.RunReport, 'step', 'report row (RunReport.step)')


def main(argv=None):
    """Run the supervisor in this process with every call timed; print where the time went."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--steps', type=int, default=2000)
    args, rest = parser.parse_known_args(argv)
    timer = Timer()
    instrument(timer)
    from rmlgs_ros.supervisor import cli
    with tempfile.TemporaryDirectory(prefix='profile_step_') as tmp:
        began = time.thread_time()
        code = cli.main(['supervisor', '--isolated', '--in-process', '--steps', str(args.steps),
                         '--report-dir', tmp, '--progress', '0', '--no-figures', *rest])
        cpu = time.thread_time() - began
        with open(glob.glob(os.path.join(tmp, '*', 'summary.json'))[0]) as f:
            summary = json.load(f)
    if code != 0:
        return code
    steps = summary['steps_done']

    def us(seconds):
        return seconds / steps * 1e6
    timed = sum(timer.seconds.values())
    groups = collections.Counter()
    for label, seconds in timer.seconds.items():
        groups['callbacks (their own code)' if label.startswith('callback ')
               else label.split(' ')[0]] += seconds
    print(f'\n{steps} steps, {summary["steps_per_second"]:.0f} steps/s; the thread\'s CPU '
          f'{cpu:.2f} s (start-up included), in the timed calls {timed:.2f} s = '
          f'{us(timed):.0f} us a step')
    print('\nus of CPU a step, by kind')
    for group, seconds in groups.most_common():
        print(f'  {group:<48} {us(seconds):8.1f}')
    print(f'\n{"call":<48} {"us/step":>8} {"calls/step":>10} {"us/call":>8}')
    for label, seconds in timer.seconds.most_common():
        calls = timer.calls[label]
        print(f'  {label:<46} {us(seconds):8.1f} {calls / steps:10.2f} '
              f'{seconds / calls * 1e6:8.1f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
