"""The engine and the world learning on their own, with no ROS: a quick demonstration."""

import argparse
import time

from rmlgs_ros.core.experiment import Experiment
from rmlgs_ros.core.reinforcement import performance_line
from rmlgs_ros.core.world import ENV_TYPES, WorldConfig


def main(argv=None):
    """Run the whole hierarchy as one pure loop and print its performance."""
    parser = argparse.ArgumentParser(prog='demo', description='RMLGS without ROS: the world, '
                                     'LCS-C, LCS-1, LCS-2 and the trainer in one loop.')
    parser.add_argument('--env-type', type=int, default=1, choices=sorted(ENV_TYPES))
    parser.add_argument('--steps', type=int, default=2000)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--every', type=int, default=500, help='steps between progress lines')
    args = parser.parse_args(argv)
    experiment = Experiment(WorldConfig(env_type=args.env_type), seed=args.seed)
    start = time.perf_counter()
    for step in range(args.steps):
        experiment.step()
        if (step + 1) % args.every == 0 or step + 1 == args.steps:
            print(performance_line(step, experiment.program.summary()))
    rate = args.steps / (time.perf_counter() - start)
    print(f'{args.steps} steps in one process without ROS: {rate:.0f} steps/s')
    return 0
