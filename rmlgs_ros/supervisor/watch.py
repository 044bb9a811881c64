"""
``watch``: a run's progress bar from another terminal, with or without the ros2 command line.

It follows the run's ``performance_data`` in this terminal's ROS domain; N is ``--steps``, else
the world's ``steps`` parameter.
"""

import argparse
import os
import sys

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter_client import AsyncParameterClient
from rmlgs_ros import contract as c
from rmlgs_ros.conversions import performance_from_ros
from rmlgs_ros.lifecycle import StopRequest
from tqdm import tqdm

BAR_FORMAT = 'step {n_fmt}/{total_fmt} |{bar}| {rate_fmt}, {remaining} left'


def progress_bar(total, every: float = 1.0, **kwargs) -> tqdm:
    """Return a run's progress bar: step k/N, steps/s, time left, redrawn every ``every`` s."""
    return tqdm(total=total, unit='step', bar_format=BAR_FORMAT, mininterval=every,
                smoothing=0, dynamic_ncols=True, **kwargs)


class Watcher:
    """A node that moves a progress bar with the steps of ``performance_data``."""

    def __init__(self, node, namespace: str, steps: int = None):
        self.node, self.bar, self.asked = node, progress_bar(steps or None), None
        self.world = AsyncParameterClient(node, namespace.rstrip('/') + '/world')
        c.subscribe(node, c.PERFORMANCE_DATA, self.on_data)

    def on_data(self, msg) -> None:
        """Move the bar to the step the trainer's figures are of."""
        try:
            done = performance_from_ros(msg)['step'] + 1
        except ValueError:
            return
        self.bar.update(max(0, done - self.bar.n))

    def ask_total(self) -> None:
        """Ask the world for the run's steps once its parameter service is there."""
        if self.bar.total is None and self.asked is None and self.world.services_are_ready():
            self.asked = self.world.get_parameters(['steps'])
        if self.asked is not None and self.asked.done() and self.bar.total is None:
            result = self.asked.result()
            steps = result.values[0].integer_value if result and result.values else 0
            self.bar.total = steps or None
            self.bar.refresh()

    @property
    def finished(self) -> bool:
        """Whether the run's last step came."""
        return self.bar.total is not None and self.bar.n >= self.bar.total


def main(argv=None) -> int:
    """Follow a run (``watch --help``); exit 0 at its end or on Ctrl-C."""
    parser = argparse.ArgumentParser(prog='watch', description="Show a run's progress (step k "
                                     'of N, steps/s, time left) from its performance_data, in '
                                     'the ROS domain of ROS_DOMAIN_ID.')
    parser.add_argument('--namespace', default='/', help="the run's namespace (default /)")
    parser.add_argument('--steps', type=int, help="the run's steps (default: the world's)")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    namespace = '/' + args.namespace.strip('/')
    context = rclpy.Context()
    context.init()
    node = rclpy.create_node(f'watch_{os.getpid()}', namespace=namespace, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    print(f'watching {namespace.rstrip("/")}/{c.PERFORMANCE_DATA} in ROS domain '
          f'{context.get_domain_id()} (Ctrl-C to stop)', flush=True)
    watcher = Watcher(node, namespace, args.steps)
    with StopRequest() as stop:
        while not stop.requested and not watcher.finished:
            executor.spin_once(timeout_sec=0.2)
            watcher.ask_total()
    watcher.bar.close()
    executor.shutdown()
    node.destroy_node()
    context.try_shutdown()
    return 0
