#!/usr/bin/env python3
"""
Speed benchmark: steps per second of RMLGS with and without ROS 2, against a plain rclpy ring.

(i) the pure core loop (``Experiment``, no ROS); (ii) the five nodes in one process (the
supervisor with ``--in-process``: one executor); (iii) the five nodes as processes (the
supervisor). A step of RMLGS has 5 hops on its critical path: world -> lcs_c -> lcs_1/lcs_2 ->
world -> trainer -> world (the world applies the move that lcs_x sends it and publishes what it
applied; the trainer records the step on that, and the world starts the next step on the
trainer's step_done); the other messages (observation and state to the trainer, LCS-C's action
to the trainer, the rewards, the record to the supervisor) are off that path. The ceiling is a
plain rclpy ring of ``--hops`` hops (default 4, issue 12's target; 4 was the path before the
world sent what it applied, 3 before the world waited for the record): one ``std_msgs/String``
of the same size passed round with the same QoS and the same executor (``make_executor``, spun
like the nodes spin), its nodes in one process, and each its own process. The skeleton sends
every message of a step between six plain nodes (the monitor and LCS-2 included), with no work
done on them (the performance line and data every 10th step, as the trainer's default
``performance_period``). Steps per second of the supervisor are its own measure (from the moment
every node is discovered to the last step recorded); peak memory is each process's VmHWM from
/proc. Every ROS run takes a free domain (``DomainLock``) and keeps discovery to this machine.
Each figure is the median of ``--repeats`` runs.

  scripts/bench_speed.py [--quick] [--steps 5000] [--repeats 3] [--hops 4] [--json PATH]
                         [--supervisor-args '--checkpoint-period 0']

Run it with a venv's python (``.venv/kilted/bin/python scripts/bench_speed.py``): the supervisor
and the node executables are taken from that venv's bin.
"""

import argparse
import glob
import json
import os
import platform
import re
import shlex
import statistics
import subprocess
import sys
import tempfile
import time

HOPS = 4  # issue 12's ring; a step's own path is 5: world -> lcs_c -> lcs_x -> world -> trainer
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# Issue 12's targets: the ratio named, at least this much.
TARGETS = {'in_process_vs_skeleton': 0.50, 'in_process': 0.25, 'processes_vs_skeleton': 0.75}
PAYLOAD = 'step=123456 bits=10100'
STALL = 20.0  # seconds without a step: a ring or skeleton run lost a message (run it again)
ENV_ROBOTS = {1: 1, 2: 1, 3: 3, 4: 3}


# --- memory --------------------------------------------------------------------------------

def vm_hwm_kib(pid: int):
    """Return the peak resident set (VmHWM, KiB) of a running process, or None."""
    try:
        with open(f'/proc/{pid}/status') as f:
            for line in f:
                if line.startswith('VmHWM:'):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def children_of(pid: int) -> list:
    """Return the pids whose parent is ``pid``."""
    found = []
    for status in glob.glob('/proc/[0-9]*/status'):
        try:
            with open(status) as f:
                for line in f:
                    if line.startswith('PPid:'):
                        if int(line.split()[1]) == pid:
                            found.append(int(status.split('/')[2]))
                        break
        except OSError:
            continue
    return found


def process_name(pid: int) -> str:
    """Return a node's name from its command line (``__node:=name``), else the program's."""
    try:
        with open(f'/proc/{pid}/cmdline', 'rb') as f:
            argv = f.read().decode(errors='replace').split('\0')
    except OSError:
        return str(pid)
    for arg in argv:
        if arg.startswith('__node:='):
            return arg.split('=', 1)[1]
        if arg.startswith('--pattern-node='):
            return arg.split('=', 1)[1]
    script = len(argv) > 1 and 'python' in os.path.basename(argv[0])
    return os.path.basename(argv[1] if script else argv[0])


class MemoryWatch:
    """Polls the peak memory of a process and of its children while it runs."""

    def __init__(self, proc, label: str, children=True):
        self.proc, self.label, self.children = proc, label, children
        self.peak = {}

    def poll(self):
        pids = {self.label: self.proc.pid}
        if self.children:
            for pid in children_of(self.proc.pid):
                pids[process_name(pid)] = pid
        for name, pid in pids.items():
            value = vm_hwm_kib(pid)
            if value is not None:
                self.peak[name] = max(value, self.peak.get(name, 0))

    def wait(self, timeout: float):
        deadline = time.monotonic() + timeout
        while self.proc.poll() is None:
            self.poll()
            if time.monotonic() > deadline:
                stop(self.proc)
                raise RuntimeError(f'{self.label} did not finish within {timeout:.0f} s')
            time.sleep(0.1)
        return self.proc.returncode


def stop(proc):
    """Stop a process this script started: SIGINT, SIGTERM, SIGKILL (supervisor.processes)."""
    from rmlgs_ros.supervisor.processes import stop_popens
    stop_popens({'proc': proc}, group=False)


# --- (i) the pure core ---------------------------------------------------------------------

def bench_pure(steps: int, env_type: int, seed: int) -> float:
    from rmlgs_ros.core.experiment import Experiment
    from rmlgs_ros.core.world import WorldConfig
    experiment = Experiment(WorldConfig(env_type=env_type), seed=seed)
    start = time.perf_counter()
    experiment.run(steps)
    return steps / (time.perf_counter() - start)


# --- (ii) and (iii) the supervisor ---------------------------------------------------------

def params_file(folder: str, env_type: int, steps: int, lcs=None) -> str:
    """
    Write a copy of config/rmlgs.yaml with this run's values; return its path.

    ``lcs`` maps ``lcs.*`` names to values for every LCS. The world's run values go in too:
    rcl lets a node-specific entry of the file (``world:``) beat the supervisor's wildcard
    ``-p`` overrides, which made every run env type 1 before the supervisor put its nodes in a
    namespace (where the ``world:`` entries no longer apply at all). The env type is checked
    after the run either way.
    """
    with open(os.path.join(ROOT, 'config', 'rmlgs.yaml')) as f:
        text = f.read()
    values = {'world.env_type': env_type, 'steps': steps, 'recorders': 1,
              **{f'lcs.{k}': v for k, v in (lcs or {}).items()}}
    for key, value in values.items():
        text, n = re.subn(rf'^(\s+){re.escape(key)}:[^#\n]*', rf'\g<1>{key}: {value} ', text,
                          count=1, flags=re.M)
        if n != 1:
            raise RuntimeError(f'config/rmlgs.yaml has no {key}')
    path = os.path.join(folder, 'params.yaml')
    with open(path, 'w') as f:
        f.write(text)
    return path


def bench_supervisor(steps: int, env_type: int, seed: int, in_process: bool, timeout: float,
                     lcs=None, extra=()):
    """Run the supervisor once; return (steps/s, {process: VmHWM KiB})."""
    exe = os.path.join(os.path.dirname(sys.executable), 'supervisor')
    with tempfile.TemporaryDirectory(prefix='bench_speed_') as tmp:
        argv = [exe, '--isolated', '--steps', str(steps), '--env-type', str(env_type),
                '--seed', str(seed), '--report-dir', tmp, '--progress', '0',
                '--params-file', params_file(tmp, env_type, steps, lcs)]
        if in_process:
            argv.append('--in-process')
        argv += list(extra)
        with open(os.path.join(tmp, 'supervisor.out'), 'w') as out:
            proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=out,
                                    stderr=subprocess.STDOUT)
            watch = MemoryWatch(proc, 'supervisor', children=not in_process)
            code = watch.wait(timeout)
        summaries = glob.glob(os.path.join(tmp, '*', 'summary.json'))
        if code != 0 or len(summaries) != 1:
            with open(os.path.join(tmp, 'supervisor.out')) as f:
                raise RuntimeError(f'supervisor exited {code}:\n{f.read()[-2000:]}')
        with open(summaries[0]) as f:
            summary = json.load(f)
        with open(os.path.join(os.path.dirname(summaries[0]), 'steps.csv')) as f:
            f.readline()
            robots = f.readline().split(',')[3].count(':')
    if summary['steps_done'] != steps:
        raise RuntimeError(f'supervisor did {summary["steps_done"]} of {steps} steps')
    if robots != ENV_ROBOTS[env_type]:
        raise RuntimeError(f'env type {env_type} asked, the run had {robots} robot(s)')
    return summary['steps_per_second'], watch.peak


# --- the ceilings: plain rclpy nodes passing messages, no work ------------------------------

# A pattern: node -> {topic it takes: topics it then publishes}; the first node drives: it
# publishes its outputs to start a step and counts a step each time its input arrives.
def ring(hops: int) -> dict:
    """Return the pattern of a plain ring of ``hops`` hops (hop0 drives it)."""
    return {f'hop{i}': {f'hop{i}': [f'hop{(i + 1) % hops}'] if i else []} for i in range(hops)}


# Each node: input topic -> what it publishes on it. The first node drives: once every one of
# its inputs came, the step is done and it publishes the next step's first messages (NEXT).
SKELETON = {  # every message of an RMLGS step (LCS-1 chosen), typed, with no work done on it
    # The world applies the move at once (applied) and starts the next step once it has the
    # trainer's step_done: 5 hops, world -> lcs_c -> lcs_1 -> world -> trainer -> world.
    'world': {'lcs_1/cmd_move': ['applied'], 'step_done': []},
    'lcs_c': {'observation': ['lcs_1/input', 'lcs_c/action'], 'lcs_c/reward': [],
              'step_done': []},
    'lcs_1': {'lcs_1/input': ['lcs_1/cmd_move', 'lcs_1/action'], 'lcs_1/reward': [],
              'observation': [], 'step_done': []},
    'lcs_2': {'observation': [], 'step_done': []},  # not chosen: it checks and follows
    'trainer': {'observation': [], 'world_state': [], 'lcs_c/action': ['lcs_c/reward'],
                'lcs_1/action': ['lcs_1/reward'],
                'applied': ['step_done', 'step_record', 'performance', 'performance_data']},
    'monitor': {'step_record': [], 'performance_data': []},
}
NEXT = {'ring': ['hop1'], 'skeleton': ['observation', 'world_state']}
EVERY = {'performance': 10, 'performance_data': 10}  # the trainer's performance_period
PATTERNS = {'ring': ring(HOPS), 'skeleton': SKELETON}
RECORD = '{"step": 123456, ' + 'x' * 280 + '}'  # about the size of a step record


def _messages(topics):
    """Return one message of each topic, of the contract's type (the ring's: a String)."""
    from rmlgs_ros import contract, conversions as cv
    from rmlgs_ros.core.reinforcement import performance_line, ReinforcementProgram
    from std_msgs.msg import String
    state = {'goal': (10, 10), 'light': (3, 4), 'robots': [(0, 0)]}
    build = {
        'observation': lambda: cv.bits_to_ros(123456, '10100'),
        'world_state': lambda: cv.state_to_ros(123456, state),
        'lcs_c/action': lambda: cv.bits_to_ros(123456, '0'),
        'lcs_1/input': lambda: cv.bits_to_ros(123456, '0100'),
        'lcs_1/action': lambda: cv.bits_to_ros(123456, '0100'),
        'lcs_1/cmd_move': lambda: cv.move_to_ros(123456, (1, 0), 1),
        'lcs_c/reward': lambda: cv.reward_to_ros(123456, 3.0),
        'lcs_1/reward': lambda: cv.reward_to_ros(123456, 3.0),
        'step_done': lambda: cv.step_done_to_ros(123456),
        'applied': lambda: cv.applied_to_ros(123456, {'applied': (1, 0), 'robot_after': (1, 0),
                                                      'light_after': (3, 4)}),
        'step_record': lambda: String(data=RECORD),
        'performance': lambda: String(data=performance_line(
            123456, ReinforcementProgram().summary())),
        'performance_data': lambda: cv.performance_to_ros(
            123456, ReinforcementProgram().summary()),
    }
    out = {}
    for topic in topics:
        if topic in contract.TOPICS:
            out[topic] = (contract.TOPICS[topic], build[topic]())
        else:  # the ring
            out[topic] = ((String, contract.STEP_QOS), String(data=PAYLOAD))
    return out


def _pattern_node(context, pattern: str, name: str, namespace: str, on_count=None):
    """Build one node of a pattern; return (node, its publishers, the driver's outputs)."""
    from rclpy.node import Node
    rules = PATTERNS[pattern][name]
    node = Node(name, namespace=namespace, context=context, use_global_arguments=False)
    outs_all = {t for outs in rules.values() for t in outs}
    if name == next(iter(PATTERNS[pattern])):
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
    return node, pubs, lambda: publish(NEXT[pattern])


def pattern_driver(pattern: str, steps: int, namespace: str, domain: int, local: bool) -> float:
    """
    Run the driver (and, with ``local``, every node of the pattern on the same executor).

    Return steps per second: each step is one message round the critical path.
    """
    import rclpy
    from rclpy.task import Future
    from rmlgs_ros.nodes.base import make_executor, spin_for, SPIN_TIMEOUT
    context = rclpy.Context()
    context.init(domain_id=domain)
    executor = make_executor(context)
    state = {'count': 0}
    finished = Future()

    def count():
        state['count'] += 1
        if state['count'] >= steps:
            finished.set_result(state['count'])
        return state['count'] < steps

    names = list(PATTERNS[pattern])
    nodes = []
    for name in names if local else names[:1]:
        node, _, start = _pattern_node(context, pattern, name, namespace,
                                       count if name == names[0] else None)
        nodes.append((node, start))
        executor.add_node(node)
    graph, start = nodes[0]
    topics = {t for rules in PATTERNS[pattern].values() for t, outs in rules.items()}
    topics |= {o for rules in PATTERNS[pattern].values() for outs in rules.values()
               for o in outs if o != 'performance'}
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:  # every topic has its publisher and its subscriber
        executor.spin_once(timeout_sec=SPIN_TIMEOUT)
        if all(graph.count_subscribers(f'{namespace}/{t}') >= 1
               and graph.count_publishers(f'{namespace}/{t}') >= 1 for t in topics):
            break
    else:
        raise RuntimeError(f'the {pattern} never connected')
    time.sleep(0.5)  # let matching settle on every side
    began = time.perf_counter()
    start()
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


def pattern_node(pattern: str, name: str, namespace: str, domain: int) -> int:
    """Run one node of a pattern as its own process until SIGINT."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rmlgs_ros.nodes.base import make_executor, spin_for
    rclpy.init(domain_id=domain)
    node, _, _ = _pattern_node(None, pattern, name, namespace)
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


def bench_pattern(pattern: str, steps: int, processes: bool, timeout: float):
    """Run a pattern once in a domain of its own; return (steps/s, {process: VmHWM KiB})."""
    from rmlgs_ros.supervisor.isolation import DomainLock, isolated_env
    me = os.path.abspath(__file__)
    names = list(PATTERNS[pattern])
    lock = DomainLock()
    domain = lock.acquire()
    try:
        env = isolated_env(domain)
        namespace = f'/{pattern}_{os.getpid()}_{domain}'
        common = ['--pattern', pattern, '--namespace', namespace, '--domain', str(domain),
                  '--hops', str(HOPS)]
        others = []
        if processes:
            for name in names[1:]:
                others.append(subprocess.Popen([sys.executable, me, f'--pattern-node={name}',
                                                *common], env=env, stdin=subprocess.DEVNULL))
        with tempfile.TemporaryFile('w+') as out:
            driver = subprocess.Popen(
                [sys.executable, me, '--pattern-driver', '--steps', str(steps), *common]
                + ([] if processes else ['--local']),
                env=env, stdin=subprocess.DEVNULL, stdout=out)
            watches = [MemoryWatch(driver, f'{names[0]} (driver)', children=False)] + \
                [MemoryWatch(proc, name, children=False)
                 for name, proc in zip(names[1:], others)]
            try:
                deadline = time.monotonic() + timeout
                while driver.poll() is None:
                    for w in watches:
                        w.poll()
                    if time.monotonic() > deadline:
                        raise RuntimeError(f'the {pattern} driver did not finish')
                    time.sleep(0.1)
            finally:
                for proc in [driver] + others:
                    stop(proc)
            out.seek(0)
            text = out.read()
        if driver.returncode != 0:
            raise RuntimeError(f'{pattern} driver exited {driver.returncode}: {text[-1000:]}')
        rate = json.loads(text.strip().splitlines()[-1])['rate']
    finally:
        lock.release()
    peak = {}
    for w in watches:
        peak.update(w.peak)
    return rate, peak


# --- the report ----------------------------------------------------------------------------

def machine() -> dict:
    model = '?'
    try:
        with open('/proc/cpuinfo') as f:
            for line in f:
                if line.startswith('model name'):
                    model = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    return {'nproc': os.cpu_count(), 'cpu': model, 'python': platform.python_version(),
            'ros_distro': os.environ.get('ROS_DISTRO'), 'executable': sys.executable}


def code_version() -> str:
    """Return the checkout's commit, and which files differ from it (others edit too)."""
    try:
        head = subprocess.run(['git', '-C', ROOT, 'rev-parse', '--short', 'HEAD'],
                              capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(['git', '-C', ROOT, 'status', '--short', '--', 'rmlgs_ros',
                                'config'], capture_output=True, text=True,
                               check=True).stdout.split('\n')
    except (OSError, subprocess.CalledProcessError):
        return 'unknown'
    changed = [line[3:] for line in dirty if line.strip()]
    return head + (f' + uncommitted {", ".join(changed)}' if changed else '')


def median_peaks(peaks: list) -> dict:
    names = sorted({n for p in peaks for n in p})
    return {n: statistics.median(p[n] for p in peaks if n in p) for n in names}


def main(argv=None):
    global HOPS
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--steps', type=int, default=5000, help='steps per run (default 5000)')
    parser.add_argument('--pure-steps', type=int, default=20000,
                        help='steps per pure-core run (default 20000)')
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--env-type', type=int, default=1)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--timeout', type=float, default=300.0, help='seconds per ROS run')
    parser.add_argument('--quick', action='store_true', help='smoke run: 1 run of 500 steps')
    parser.add_argument('--hops', type=int, default=HOPS,
                        help=f'hops of the ceiling ring (default {HOPS}, the target of '
                        'issue 12; a step has 5: world -> lcs_c -> lcs_x -> world -> trainer '
                        '-> world)')
    parser.add_argument('--supervisor-args', default='',
                        help='more arguments for the supervisor, e.g. "--checkpoint-period 0"')
    parser.add_argument('--json', metavar='PATH')
    # The pattern's own processes (used by this script itself).
    parser.add_argument('--pattern', choices=sorted(PATTERNS), help=argparse.SUPPRESS)
    parser.add_argument('--pattern-driver', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--pattern-node', help=argparse.SUPPRESS)
    parser.add_argument('--local', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--namespace', help=argparse.SUPPRESS)
    parser.add_argument('--domain', type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    HOPS = args.hops
    PATTERNS['ring'] = ring(HOPS)
    if args.pattern_node:
        return pattern_node(args.pattern, args.pattern_node, args.namespace, args.domain)
    if args.pattern_driver:
        rate = pattern_driver(args.pattern, args.steps, args.namespace, args.domain, args.local)
        print(json.dumps({'rate': rate}), flush=True)
        return 0
    if args.quick:
        args.steps, args.pure_steps, args.repeats = 500, 2000, 1

    info = machine()
    extra = shlex.split(args.supervisor_args)
    print(f'bench_speed: {info["nproc"]} CPUs ({info["cpu"]}), python {info["python"]}, '
          f'{args.repeats} runs each, env type {args.env_type}, {args.steps} steps per ROS run'
          + (f', supervisor {" ".join(extra)}' if extra else ''), flush=True)
    info['code'] = code_version()
    print(f'code: {info["code"]}', flush=True)
    results = {'machine': info, 'supervisor_args': extra, 'steps': args.steps,
               'pure_steps': args.pure_steps, 'repeats': args.repeats, 'hops': HOPS,
               'env_type': args.env_type, 'runs': {}}
    cases = [
        ('pure', lambda: (bench_pure(args.pure_steps, args.env_type, args.seed), {})),
        ('in_process', lambda: bench_supervisor(args.steps, args.env_type, args.seed, True,
                                                args.timeout, extra=extra)),
        ('ring_in_process', lambda: bench_pattern('ring', args.steps, False, args.timeout)),
        ('skeleton_in_process', lambda: bench_pattern('skeleton', args.steps, False,
                                                      args.timeout)),
        ('processes', lambda: bench_supervisor(args.steps, args.env_type, args.seed, False,
                                               args.timeout, extra=extra)),
        ('ring_processes', lambda: bench_pattern('ring', args.steps, True, args.timeout)),
        ('skeleton_processes', lambda: bench_pattern('skeleton', args.steps, True,
                                                     args.timeout)),
    ]
    for name, run in cases:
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
        results['runs'][name] = {'rates': rates, 'median': statistics.median(rates),
                                 'peak_kib': median_peaks(peaks)}
    r = {k: v['median'] for k, v in results['runs'].items()}
    ratios = {'in_process': r['in_process'] / r['ring_in_process'],
              'processes': r['processes'] / r['ring_processes'],
              'in_process_vs_skeleton': r['in_process'] / r['skeleton_in_process'],
              'processes_vs_skeleton': r['processes'] / r['skeleton_processes']}
    holds = {k: ratios[k] >= v for k, v in TARGETS.items()}
    results.update({'ratios': ratios, 'targets': TARGETS, 'targets_hold': holds})
    print()
    print(f'{"what":<58} {"steps/s":>8}  {"runs":<20}')
    print('-' * 90)
    skeleton = len(SKELETON)
    rows = [('pure', '(i) pure core loop (Experiment, no ROS)'),
            ('in_process', '(ii) 5 nodes + supervisor, one process, one executor'),
            ('ring_in_process', f'     ceiling: {HOPS}-hop rclpy ring, one process'),
            ('skeleton_in_process', '     skeleton: every message of a step, no work, '
                                    'one process'),
            ('processes', '(iii) 5 node processes + supervisor'),
            ('ring_processes', f'     ceiling: {HOPS}-hop rclpy ring, {HOPS} processes'),
            ('skeleton_processes', '     skeleton: every message of a step, no work, '
                                   f'{skeleton} proc.')]
    for key, label in rows:
        runs = ' '.join(f'{v:.0f}' for v in results['runs'][key]['rates'])
        print(f'{label:<58} {r[key]:>8.0f}  {runs:<20}')
    print()
    print(f'(ii) / ceiling = {ratios["in_process"]:.2f}   (iii) / ceiling = '
          f'{ratios["processes"]:.2f}')
    print(f'(ii) / skeleton = {ratios["in_process_vs_skeleton"]:.2f}   (iii) / skeleton = '
          f'{ratios["processes_vs_skeleton"]:.2f}')
    names = {'in_process_vs_skeleton': '(ii) / skeleton', 'in_process': '(ii) / ceiling',
             'processes_vs_skeleton': '(iii) / skeleton'}
    print('Targets (issue 12): ' + ';  '.join(
        f'{names[k]} >= {v:.2f}: {ratios[k]:.2f} ' + ('met' if holds[k] else 'MISSED')
        for k, v in TARGETS.items()))
    print(f'Ceiling: one ring round trip = one step = {HOPS} hops; the critical path of a step '
          'has 5 (world -> lcs_c -> lcs_x -> world -> trainer -> world: the trainer records '
          'the step on what the world applied).')
    publishes = sum(len({t for outs in rules.values() for t in outs})
                    for rules in SKELETON.values()) + len(NEXT['skeleton'])
    print(f'Skeleton: the {publishes} '
          'publishes of a step (observation, state, 2 actions, the forward, the move, applied, '
          '2 rewards, step_done, record; performance line and data every 10th step) with the '
          f'contract types, {skeleton} nodes (LCS-2 takes the observation and step_done); '
          '5 hops, as the real step.')
    print()
    print('Peak memory (VmHWM, MiB, median of the runs)')
    for key in ('in_process', 'processes', 'ring_in_process', 'ring_processes',
                'skeleton_in_process', 'skeleton_processes'):
        peak = results['runs'][key]['peak_kib']
        print(f'  {key:<20} ' + ', '.join(f'{n} {v / 1024:.0f}' for n, v in peak.items()))
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(results, f, indent=1)
        print(f'results: {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
