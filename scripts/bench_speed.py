#!/usr/bin/env python3
"""
Speed benchmark: steps per second of RMLGS with and without ROS 2, against a plain rclpy ring.

(i) the pure core loop; (ii) the five nodes in one process (``supervisor --in-process``);
(iii) the five nodes as processes. The ceilings: a plain rclpy ring of ``--hops`` hops, and a
skeleton that sends every message of a step between six plain nodes with no work done (each in
one process, and each node its own process). Peak memory: each process's VmHWM. Each figure is
the median of ``--repeats`` runs (docs/results.md says what each one measures). Last, a Ctrl-C
stop: from SIGINT to the supervisor's process group until it and every node are gone.

  scripts/bench_speed.py [--quick] [--steps 5000] [--repeats 3] [--hops 4] [--json PATH]
                         [--supervisor-args '--checkpoint-period 0']
"""

import argparse
import json
import os
import pathlib
import signal
import statistics
import sys
import tempfile
import time

import benchlib
from rmlgs_ros.supervisor.isolation import DomainLock, isolated_env

HOPS = 4  # the ring's default; a step's own path is 5: world -> lcs_c -> lcs_x -> world -> trainer
# The targets: the ratio named, at least this much.
TARGETS = {'in_process_vs_skeleton': 0.50, 'in_process': 0.25, 'processes_vs_skeleton': 0.75}
STOP_TARGET = 3.0  # seconds from Ctrl-C until every process of the run is gone
PAYLOAD = 'step=123456 bits=10100'
STALL = 20.0  # seconds without a step: a ring or skeleton run lost a message (run it again)


def bench_pure(steps: int, env_type: int, seed: int) -> float:
    """Run the pure core loop; return its steps per second."""
    from rmlgs_ros.core.experiment import Experiment
    from rmlgs_ros.core.world import WorldConfig
    experiment = Experiment(WorldConfig(env_type=env_type), seed=seed)
    start = time.perf_counter()
    experiment.run(steps)
    return steps / (time.perf_counter() - start)


def bench_supervisor(args, in_process: bool):
    """Run the supervisor once; return (steps/s, {process: VmHWM KiB})."""
    peaks = benchlib.Peaks(children=not in_process)
    extra = (['--in-process'] if in_process else []) + args.supervisor_args
    rate = benchlib.supervisor_run(args.steps, args.env_type, args.seed, args.timeout, extra,
                                   poll=peaks)
    return rate, peaks.by_name()


def bench_stop(args) -> float:
    """Stop a supervised run with Ctrl-C after 200 steps; return the seconds until all are gone."""
    with tempfile.TemporaryDirectory(prefix='bench_') as tmp:
        run = benchlib.start_supervisor(tmp, 1_000_000, args.env_type, args.seed,
                                        args.supervisor_args)
        try:
            deadline = time.monotonic() + args.timeout
            folder = pathlib.Path(tmp)
            while sum(p.read_text().count('\n') for p in folder.glob('*/steps.csv')) <= 200:
                if run.returncode is not None or time.monotonic() > deadline:
                    raise RuntimeError(f'no 200 steps (exit {run.returncode})')
                time.sleep(0.05)
            tree = {run.popen.pid, *benchlib.descendants({run.popen.pid})}
            start = time.perf_counter()
            os.killpg(run.popen.pid, signal.SIGINT)
            while any(benchlib.alive(pid) for pid in tree):
                if time.perf_counter() - start > args.timeout:
                    raise RuntimeError('the run did not stop')
                time.sleep(0.005)
            return time.perf_counter() - start
        finally:
            run.stop()


# A pattern: node -> {topic it takes: topics it then publishes on it}. The first node drives:
# once every one of its inputs came, the step is done and it publishes the next step's first
# messages (NEXT).
SKELETON = {  # every message of an RMLGS step (LCS-1 chosen), typed, with no work done on it
    # The world applies the move at once (applied) and starts the next step once it has the
    # trainer's step_done: 5 hops, world -> lcs_c -> lcs_1 -> world -> trainer -> world.
    'world': {'lcs_1/cmd_move': ['applied'], 'step_done': []},
    'lcs_c': {'observation': ['lcs_1/input', 'lcs_c/action'], 'world_state': [],
              'lcs_c/reward': [], 'applied': [], 'step_done': []},
    'lcs_1': {'lcs_1/input': ['lcs_1/cmd_move', 'lcs_1/action'], 'lcs_1/reward': [],
              'observation': [], 'applied': [], 'step_done': []},
    'lcs_2': {'observation': [], 'applied': [], 'step_done': []},  # it checks and follows
    'trainer': {'observation': [], 'world_state': [], 'lcs_c/action': ['lcs_c/reward'],
                'lcs_1/action': ['lcs_1/reward'],
                'applied': ['step_done', 'step_record', 'performance', 'performance_data']},
    # The monitor checks each record against the world's messages of its step.
    'monitor': {'observation': [], 'world_state': [], 'applied': [], 'step_record': [],
                'performance_data': []},
}
NEXT = {'ring': ['hop1'], 'skeleton': ['observation', 'world_state']}
EVERY = {'performance': 10, 'performance_data': 10}  # the trainer's performance_period
RECORD = '{"step": 123456, ' + 'x' * 280 + '}'  # about the size of a step record


def patterns(hops: int) -> dict:
    """Return the patterns by name: a plain ring of ``hops`` hops (hop0 drives), the skeleton."""
    ring = {f'hop{i}': {f'hop{i}': [f'hop{(i + 1) % hops}'] if i else []} for i in range(hops)}
    return {'ring': ring, 'skeleton': SKELETON}


def _messages(topics):
    """Return one message of each topic, of the contract's type (the ring's: a String)."""
    from rmlgs_ros import contract, conversions as cv
    from rmlgs_ros.core.reinforcement import performance_line, ReinforcementProgram
    from std_msgs.msg import String
    state, summary = {'goal': (10, 10), 'light': (3, 4), 'robots': [(0, 0)]}, \
        ReinforcementProgram().summary()
    applied = {'applied': (1, 0), 'robot_after': (1, 0), 'light_after': (3, 4)}
    built = {'observation': cv.bits_to_ros(123456, '10100'),
             'world_state': cv.state_to_ros(123456, state),
             'lcs_c/action': cv.bits_to_ros(123456, '0'),
             'lcs_1/input': cv.bits_to_ros(123456, '0100'),
             'lcs_1/action': cv.bits_to_ros(123456, '0100'),
             'lcs_1/cmd_move': cv.move_to_ros(123456, (1, 0), 1),
             'lcs_c/reward': cv.reward_to_ros(123456, 3.0),
             'lcs_1/reward': cv.reward_to_ros(123456, 3.0),
             'step_done': cv.step_done_to_ros(123456),
             'applied': cv.applied_to_ros(123456, applied),
             'step_record': String(data=RECORD),
             'performance': String(data=performance_line(123456, summary)),
             'performance_data': cv.performance_to_ros(123456, summary)}
    return {topic: (contract.TOPICS[topic], built[topic]) if topic in contract.TOPICS
            else ((String, contract.STEP_QOS), String(data=PAYLOAD)) for topic in topics}


def _pattern_node(context, pattern: str, hops: int, name: str, namespace: str, on_count=None):
    """Build one node of a pattern; return (node, a function that starts a step)."""
    from rclpy.node import Node
    nodes = patterns(hops)[pattern]
    rules = nodes[name]
    node = Node(name, namespace=namespace, context=context, use_global_arguments=False)
    outs_all = {t for outs in rules.values() for t in outs}
    if name == next(iter(nodes)):
        outs_all |= set(NEXT[pattern])  # the driver starts each step
    kinds = _messages(outs_all | set(rules))
    pubs, messages = {}, {}
    for topic in outs_all:
        (msg_type, qos), msg = kinds[topic]
        pubs[topic] = node.create_publisher(msg_type, topic, qos)
        messages[topic] = msg

    calls = dict.fromkeys(outs_all, 0)

    def publish(topics):
        for topic in topics:
            calls[topic] += 1
            if calls[topic] % EVERY.get(topic, 1) == 0:
                pubs[topic].publish(messages[topic])

    got = set()
    for topic, outs in rules.items():
        (msg_type, qos), _ = kinds[topic]
        if on_count is not None:  # the driver: a step is done when every input came
            def callback(msg, outs=outs, topic=topic):
                publish(outs)
                got.add(topic)
                if len(got) == len(rules):
                    got.clear()
                    if on_count():
                        publish(NEXT[pattern])
        else:
            def callback(msg, outs=outs):
                publish(outs)
        node.create_subscription(msg_type, topic, callback, qos)
    return node, lambda: publish(NEXT[pattern])


def _connect(executor, graph, pattern: str, nodes: dict, namespace: str) -> None:
    """Spin until every topic of the pattern has its publisher and its subscriber."""
    from rmlgs_ros.nodes.base import SPIN_TIMEOUT
    topics = {t for rules in nodes.values() for t in rules}
    topics |= {o for rules in nodes.values() for outs in rules.values() for o in outs
               if o != 'performance'}
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=SPIN_TIMEOUT)
        if all(graph.count_subscribers(f'{namespace}/{t}') >= 1
               and graph.count_publishers(f'{namespace}/{t}') >= 1 for t in topics):
            return
    raise RuntimeError(f'the {pattern} never connected')


def pattern_driver(args) -> float:
    """Run the driver (``--local``: with every node of the pattern); return its steps/s."""
    import rclpy
    from rclpy.task import Future
    from rmlgs_ros.nodes.base import make_executor, spin_for
    pattern, steps = args.pattern, args.steps
    context = rclpy.Context()
    context.init(domain_id=args.domain)
    executor = make_executor(context)
    state = {'count': 0}
    finished = Future()

    def count():
        state['count'] += 1
        if state['count'] >= steps:
            finished.set_result(state['count'])
        return state['count'] < steps

    names = list(patterns(args.hops)[pattern])
    nodes = [_pattern_node(context, pattern, args.hops, name, args.namespace,
                           count if name == names[0] else None)
             for name in (names if args.local else names[:1])]
    for node, _ in nodes:
        executor.add_node(node)
    _connect(executor, nodes[0][0], pattern, patterns(args.hops)[pattern], args.namespace)
    time.sleep(0.5)  # let matching settle on every side
    began = time.perf_counter()
    nodes[0][1]()
    moved, moved_at = 0, began
    while state['count'] < steps:  # spun as the nodes and the supervisor spin
        spin_for(executor, until=finished)
        now = time.perf_counter()
        if state['count'] != moved:
            moved, moved_at = state['count'], now
        # A message sent before its subscriber matched is lost, and nothing here re-sends it.
        if now - began > 300 or now - moved_at > STALL:
            raise RuntimeError(f'the {pattern} stalled at {state["count"]} of {steps}')
    rate = steps / (time.perf_counter() - began)
    for node, _ in nodes:
        executor.remove_node(node)
        node.destroy_node()
    executor.shutdown()
    context.try_shutdown()
    return rate


def pattern_node(args) -> int:
    """Run one node of a pattern as its own process until SIGINT."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rmlgs_ros.nodes.base import make_executor, spin_for
    rclpy.init(domain_id=args.domain)
    node, _ = _pattern_node(None, args.pattern, args.hops, args.pattern_node, args.namespace)
    executor = make_executor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            spin_for(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def bench_pattern(pattern: str, hops: int, steps: int, processes: bool, timeout: float):
    """Run a pattern once in a domain of its own; return (steps/s, {process: VmHWM KiB})."""
    names = list(patterns(hops)[pattern])
    peaks = benchlib.Peaks(children=False)
    with DomainLock() as domain, tempfile.TemporaryDirectory(prefix='bench_speed_') as tmp:
        env = isolated_env(domain)
        job = {'pattern': pattern, 'hops': hops, 'steps': steps, 'domain': domain,
               'namespace': f'/{pattern}_{os.getpid()}_{domain}', 'local': not processes}

        def me(node=None):
            return [sys.executable, os.path.abspath(__file__), '--pattern-process',
                    json.dumps({**job, 'pattern_node': node})]
        others = [benchlib.start(name, me(name), env) for name in names[1:]] if processes else []
        log = os.path.join(tmp, 'driver.out')
        driver = benchlib.start(f'{names[0]} (driver)', me(), env, log)
        code = benchlib.wait(driver, timeout, peaks, others)
        with open(log) as f:
            text = f.read()
    if code != 0:
        raise RuntimeError(f'{pattern} driver exited {code}: {text[-1000:]}')
    return json.loads(text.strip().splitlines()[-1])['rate'], peaks.by_name()


def arguments() -> benchlib.Arguments:
    """Return the command line: the benchmark's, and the pattern processes' (hidden)."""
    parser = benchlib.Arguments(__doc__, quick={'steps': 500, 'pure_steps': 2000, 'repeats': 1},
                                supervisor=True)
    parser.add_argument('--steps', type=int, default=5000, help='steps per run (default 5000)')
    parser.add_argument('--pure-steps', type=int, default=20000,
                        help='steps per pure-core run (default 20000)')
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--env-type', type=int, default=1)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--timeout', type=float, default=300.0, help='seconds per ROS run')
    parser.add_argument('--hops', type=int, default=HOPS,
                        help=f'hops of the ceiling ring (default {HOPS}: the targets are set '
                        'against it)')
    # One process of a pattern, started by this script: its settings as JSON.
    parser.add_argument('--pattern-process', type=json.loads, help=argparse.SUPPRESS)
    return parser


def cases(args) -> list:
    """Return the runs to measure: (name, a function that runs one and returns (rate, peak))."""
    def pattern(name, processes):
        return lambda: bench_pattern(name, args.hops, args.steps, processes, args.timeout)
    return [
        ('pure', lambda: (bench_pure(args.pure_steps, args.env_type, args.seed), {})),
        ('in_process', lambda: bench_supervisor(args, True)),
        ('ring_in_process', pattern('ring', False)),
        ('skeleton_in_process', pattern('skeleton', False)),
        ('processes', lambda: bench_supervisor(args, False)),
        ('ring_processes', pattern('ring', True)),
        ('skeleton_processes', pattern('skeleton', True)),
    ]


def measure(args) -> dict:
    """Run every case ``--repeats`` times; return name -> rates, median and median peaks."""
    runs = {}
    for name, run in cases(args):
        rates, peaks = [], []
        for _ in range(args.repeats):
            try:
                rate, peak = run()
            except RuntimeError as e:  # a ring or skeleton that lost a message at its start
                if name in ('pure', 'in_process', 'processes'):
                    raise
                print(f'  {name}: {str(e).splitlines()[0]}: run again', flush=True)
                rate, peak = run()
            rates.append(rate)
            peaks.append(peak)
            print(f'  {name}: {rate:.0f} steps/s', flush=True)
        names = sorted({n for p in peaks for n in p})
        runs[name] = {'rates': rates, 'median': statistics.median(rates),
                      'peak_kib': {n: statistics.median(p[n] for p in peaks if n in p)
                                   for n in names}}
    return runs


def print_rates(runs: dict, ratios: dict, hops: int) -> None:
    """Print the table of steps per second and the ratios."""
    print(f'\n{"what":<58} {"steps/s":>8}  {"runs":<20}')
    print('-' * 90)
    rows = [('pure', '(i) pure core loop (Experiment, no ROS)'),
            ('in_process', '(ii) 5 nodes + supervisor, one process, one executor'),
            ('ring_in_process', f'     ceiling: {hops}-hop rclpy ring, one process'),
            ('skeleton_in_process', '     skeleton: every message of a step, no work, '
                                    'one process'),
            ('processes', '(iii) 5 node processes + supervisor'),
            ('ring_processes', f'     ceiling: {hops}-hop rclpy ring, {hops} processes'),
            ('skeleton_processes', '     skeleton: every message of a step, no work, '
                                   f'{len(SKELETON)} proc.')]
    for key, label in rows:
        rates = ' '.join(f'{v:.0f}' for v in runs[key]['rates'])
        print(f'{label:<58} {runs[key]["median"]:>8.0f}  {rates:<20}')
    print(f'\n(ii) / ceiling = {ratios["in_process"]:.2f}   (iii) / ceiling = '
          f'{ratios["processes"]:.2f}')
    print(f'(ii) / skeleton = {ratios["in_process_vs_skeleton"]:.2f}   (iii) / skeleton = '
          f'{ratios["processes_vs_skeleton"]:.2f}')


def print_notes(ratios: dict, holds: dict, hops: int) -> None:
    """Print the targets and what the ceiling and the skeleton are."""
    names = {'in_process_vs_skeleton': '(ii) / skeleton', 'in_process': '(ii) / ceiling',
             'processes_vs_skeleton': '(iii) / skeleton'}
    print('Targets: ' + ';  '.join(
        f'{names[k]} >= {v:.2f}: {ratios[k]:.2f} ' + ('met' if holds[k] else 'MISSED')
        for k, v in TARGETS.items()))
    print(f'Ceiling: one ring round trip = one step = {hops} hops; the critical path of a step '
          'has 5 (world -> lcs_c -> lcs_x -> world -> trainer -> world: the trainer records '
          'the step on what the world applied).')
    publishes = sum(len({t for outs in rules.values() for t in outs})
                    for rules in SKELETON.values()) + len(NEXT['skeleton'])
    print(f'Skeleton: the {publishes} '
          'publishes of a step (observation, state, 2 actions, the forward, the move, applied, '
          '2 rewards, step_done, record; performance line and data every 10th step) with the '
          f'contract types, {len(SKELETON)} nodes, {sum(map(len, SKELETON.values()))} '
          'subscriptions (each node takes what it takes in the real step); 5 hops, as the real '
          'step.')


def print_memory(runs: dict) -> None:
    """Print the peak memory of each ROS case's processes."""
    print('\nPeak memory (VmHWM, MiB, median of the runs)')
    for key in ('in_process', 'processes', 'ring_in_process', 'ring_processes',
                'skeleton_in_process', 'skeleton_processes'):
        peak = runs[key]['peak_kib']
        print(f'  {key:<20} ' + ', '.join(f'{n} {v / 1024:.0f}' for n, v in peak.items()))


def main(argv=None):
    """Run the benchmark (or, with the hidden options, one process of a pattern)."""
    args = arguments().parse_args(argv)
    if args.pattern_process:
        job = argparse.Namespace(**args.pattern_process)
        if job.pattern_node:
            return pattern_node(job)
        print(json.dumps({'rate': pattern_driver(job)}), flush=True)
        return 0
    info, extra = benchlib.machine(), args.supervisor_args
    benchlib.announce('bench_speed', info, f', {args.repeats} runs each, env type '
                      f'{args.env_type}, {args.steps} steps per ROS run'
                      + (f', supervisor {" ".join(extra)}' if extra else ''))
    runs = measure(args)
    stops = [bench_stop(args) for _ in range(args.repeats)]
    r = {k: v['median'] for k, v in runs.items()}
    ratios = {'in_process': r['in_process'] / r['ring_in_process'],
              'processes': r['processes'] / r['ring_processes'],
              'in_process_vs_skeleton': r['in_process'] / r['skeleton_in_process'],
              'processes_vs_skeleton': r['processes'] / r['skeleton_processes']}
    holds = {k: ratios[k] >= v for k, v in TARGETS.items()}
    print_rates(runs, ratios, args.hops)
    print_notes(ratios, holds, args.hops)
    print_memory(runs)
    stop = statistics.median(stops)
    print(f'\nCtrl-C stop (signal -> every process gone), median {stop:.2f} s (runs '
          + ' '.join(f'{t:.2f}' for t in stops) + f'); target <= {STOP_TARGET:g} s: '
          + ('met' if stop <= STOP_TARGET else 'MISSED'))
    benchlib.write_json(args.json, {
        'machine': info, 'supervisor_args': extra, 'steps': args.steps,
        'pure_steps': args.pure_steps, 'repeats': args.repeats, 'hops': args.hops,
        'env_type': args.env_type, 'runs': runs, 'ratios': ratios, 'targets': TARGETS,
        'targets_hold': holds, 'ctrl_c_stop_s': stops, 'ctrl_c_stop_target_s': STOP_TARGET})
    return 0


if __name__ == '__main__':
    sys.exit(main())
