"""supervisor --record: a rosbag2 bag in MCAP storage, read back with rosbags, equals steps.csv."""

import collections
import csv
import json
import os

from helpers import finish, leftovers, supervisor
from rmlgs_ros import contract as c
from rmlgs_ros.conversions import (applied_from_ros, bits_from_ros, episode_from_ros,
                                   performance_from_ros, reward_from_ros, step_done_from_ros)
from rmlgs_ros.core.roles import LCS_NAMES, MOVERS
from rmlgs_ros.nodes.config import TrainerParams
from rmlgs_ros.report.writer import APPLIED_COLUMNS, step_row, versions
from rmlgs_ros.supervisor.recorder import typestore
from rosbags import rosbag2
import yaml

STEPS = 300
ARRAY = 'std_msgs/msg/UInt32MultiArray'
FLOATS = 'std_msgs/msg/Float64MultiArray'
TEXT = 'std_msgs/msg/String'
# The types of the step loop (the wire contract's), by topic.
TYPES = {c.OBSERVATION: ARRAY, c.WORLD_STATE: 'geometry_msgs/msg/PoseArray', c.EPISODE: ARRAY,
         c.APPLIED: 'std_msgs/msg/Int32MultiArray',
         c.STEP_DONE: ARRAY, c.STEP_RECORD: TEXT, c.PERFORMANCE: TEXT,
         c.PERFORMANCE_DATA: FLOATS, c.RECORDED: ARRAY,
         **{c.lcs_topic(n, 'action'): ARRAY for n in LCS_NAMES},
         **{c.lcs_topic(n, 'reward'): FLOATS for n in LCS_NAMES},
         **{c.lcs_topic(n, 'input'): ARRAY for n in MOVERS},
         **{c.lcs_topic(n, 'cmd_move'): 'geometry_msgs/msg/TwistStamped' for n in MOVERS}}


def read_bag(path):
    """Return ({topic: type}, {topic: [message, ...]}) of a bag, deserialized by rosbags."""
    store = typestore()
    types, messages = {}, collections.defaultdict(list)
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['storage_identifier'] == 'mcap' and info['version'] == 9
    with rosbag2.Reader(path) as reader:
        for connection in reader.connections:
            types[connection.topic] = connection.msgtype
        for connection, _, data in reader.messages():
            messages[connection.topic].append(store.deserialize_cdr(data, connection.msgtype))
    return types, messages


def by_step(messages, step_of):
    """Return {step: message}; a re-sent message (same step) must be the same message."""
    steps = {}
    for msg in messages:
        step = step_of(msg)
        if step in steps:
            assert repr(steps[step]) == repr(msg), (steps[step], msg)
        steps.setdefault(step, msg)
    return steps


def test_record_writes_the_runs_topics_as_an_mcap_bag(tmp_path):
    """Every topic with its type; one message per step where the step loop sends one; = csv."""
    proc, tag = supervisor(tmp_path, '--record', '--steps', str(STEPS), '--seed', '2',
                           '--env-type', '4', '--no-figures')
    out = finish(proc, tmp_path, 180)
    assert proc.returncode == 0, out
    assert leftovers(tag) == []
    (folder,) = [tmp_path / d for d in os.listdir(tmp_path)]
    with open(folder / 'steps.csv', newline='') as f:
        rows = list(csv.DictReader(f))
    with open(folder / 'episodes.csv', newline='') as f:
        episodes = list(csv.DictReader(f))
    assert len(rows) == STEPS
    assert (folder / 'bag' / 'metadata.yaml').is_file()
    info = yaml.safe_load((folder / 'bag' / 'metadata.yaml').read_text())
    assert info['rosbag2_bagfile_information']['ros_distro'] == versions()['ros_distro']
    assert versions()['ros_distro'] in ('humble', 'jazzy', 'kilted')
    mask = os.umask(0o022)
    os.umask(mask)
    modes = {str(p.relative_to(folder)): p.stat().st_mode & 0o777 for p in folder.rglob('*')
             if p.is_file()}
    assert 'summary.json' in modes and any(p.startswith('rules') for p in modes)
    assert modes == dict.fromkeys(modes, 0o666 & ~mask)
    assert list((folder / 'bag').glob('*.mcap'))
    types, messages = read_bag(folder / 'bag')
    namespace = json.loads((folder / 'config.json').read_text())['namespace']
    name = {t: f'{namespace}/{t}' for t in c.topics()}
    # Every topic of the contract that has a publisher on this branch, with its real type.
    for topic, msgtype in TYPES.items():
        assert types.get(name[topic]) == msgtype, (topic, types.get(name[topic]))
    assert set(types) <= set(name.values())

    def array_step(msg):
        return int(msg.data[0])

    def stamp_step(msg):
        return msg.header.stamp.sec

    obs = by_step(messages[name[c.OBSERVATION]], array_step)
    state = by_step(messages[name[c.WORLD_STATE]], stamp_step)
    records = by_step(messages[name[c.STEP_RECORD]], lambda m: json.loads(m.data)['step'])
    performance = by_step(messages[name[c.PERFORMANCE_DATA]],
                          lambda m: performance_from_ros(m)['step'])
    done = by_step(messages[name[c.STEP_DONE]], step_done_from_ros)
    applied = by_step(messages[name[c.APPLIED]], lambda m: applied_from_ros(m)[0])
    for topic, got in ((c.OBSERVATION, obs), (c.WORLD_STATE, state), (c.STEP_RECORD, records),
                       (c.STEP_DONE, done), (c.APPLIED, applied)):
        assert sorted(got) == list(range(STEPS)), topic
    # The figures every performance_period steps, and after the last step.
    period = TrainerParams().performance_period
    assert sorted(performance) == sorted({k for k in range(STEPS) if (k + 1) % period == 0}
                                         | {STEPS - 1})
    sent = {(lcs, what): by_step(messages[name[c.lcs_topic(lcs, what)]],
                                 stamp_step if what == 'cmd_move' else array_step)
            for lcs, what in (t.split('/') for t in TYPES if t.split('/')[0] in LCS_NAMES)}
    for row in rows:
        k = int(row['step'])
        lcs = row['lcs']
        assert bits_from_ros(obs[k], 5) == (k, row['observation'])
        light, *robots = [(int(p.position.x), int(p.position.y)) for p in state[k].poses[1:]]
        assert light == (int(row['light_x']), int(row['light_y']))
        assert ';'.join(f'{x}:{y}' for x, y in robots) == row['robots']
        assert [str(v) for v in step_row(json.loads(records[k].data))] == list(row.values())
        move, robot, light_after = applied_from_ros(applied[k])[1].values()
        assert [str(v) for v in (*move, *robot, *light_after)] == [row[column] for column in
                                                                   APPLIED_COLUMNS]
        assert bits_from_ros(sent['lcs_c', 'action'][k], 1) == (k, row['lcs_c_action'])
        assert bits_from_ros(sent[lcs, 'input'][k], 4) == (k, row['observation'][1:])
        assert bits_from_ros(sent[lcs, 'action'][k], 4) == (k, row['action'])
        assert reward_from_ros(sent['lcs_c', 'reward'][k]) == (k, float(row['lcs_c_reward']))
        assert reward_from_ros(sent[lcs, 'reward'][k]) == (k, float(row['lcs_reward']))
        assert k in sent[lcs, 'cmd_move']
    # The LCS that was not chosen sent nothing for that step.
    for lcs in MOVERS:
        chosen = {int(r['step']) for r in rows if r['lcs'] == lcs}
        for what in ('input', 'action', 'reward', 'cmd_move'):
            assert set(sent[lcs, what]) == chosen, (lcs, what)
    ended = [e for e in map(episode_from_ros, messages[name[c.EPISODE]])
             if e['outcome'] != 'stopped']
    assert [str(e['end_step']) for e in ended] == [e['end_step'] for e in episodes]
