"""
The supervisor's recorder: the run's topics as a rosbag2 bag in MCAP storage (``--record``).

It subscribes to every topic of the contract with ``raw=True`` and writes the CDR bytes as they
came, with the type the publisher announces and the message definitions of the ``rosbags``
type store. The step's topics are volatile, so it subscribes to ``step_record`` (which the
world counts before step 0) only once it is matched on every other topic, and it grants the
world how far it may run ahead of it.
"""

import importlib
import os
import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rmlgs_ros.contract import GRANT_REPEAT, STEP_RECORD, topics
from rmlgs_ros.core.files import write_text
from rmlgs_ros.nodes.graph import names_in_namespace
from rmlgs_ros.report.writer import versions
from rmlgs_ros.supervisor.grants import BAG_EVERY, BAG_READER, BAG_WINDOW, Grant

SETTLE = 1.0  # seconds, after the nodes of the run are all seen, for their endpoints to appear
QUIET = 0.5  # seconds without a message after the last step: the bag holds it all
DEPTH = 10000  # messages the recorder's subscriptions keep while it is busy (it loses none)


def typestore():
    """Return the rosbags type store of the running ROS 2 distribution (its std message types)."""
    from rosbags.typesys import get_typestore, Stores
    store = getattr(Stores, f'ROS2_{versions()["ros_distro"].upper()}', Stores.ROS2_JAZZY)
    return get_typestore(store)


def bag_qos(qos: QoSProfile):
    """Return a rclpy QoS profile as the rosbags ``Qos`` that the bag's metadata lists."""
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)
    never = QosTime(0x7FFFFFFF, 0xFFFFFFFF)  # rmw's "infinite" duration, as rosbag2 writes it
    return Qos(QosHistory[HistoryPolicy(qos.history).name],
               qos.depth, QosReliability[ReliabilityPolicy(qos.reliability).name],
               QosDurability[DurabilityPolicy(qos.durability).name], never, never,
               QosLiveliness.AUTOMATIC, never, False)


def message_class(type_name: str):
    """Return the Python class of a ROS 2 message type name (``std_msgs/msg/String``)."""
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


class Recorder(Node):
    """A node that writes every topic of the run to a rosbag2 bag (MCAP storage)."""

    def __init__(self, path: str, nodes=(), **kwargs):
        from rosbags.rosbag2 import StoragePlugin, Writer
        super().__init__('recorder', **kwargs)
        self.path = path
        self.typestore = typestore()
        self.writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.counts = {}
        self.last_write_at = time.monotonic()
        self._wanted = {self.resolve_topic_name(name): qos for name, (_, qos) in topics().items()}
        self._recording = {}
        self._nodes, self._all_seen_at = tuple(nodes), None
        self._record_topic = self.resolve_topic_name(STEP_RECORD)
        self._grant = Grant(self, BAG_READER, BAG_WINDOW, BAG_EVERY)
        self._grant.update(0)
        self.create_timer(GRANT_REPEAT, lambda: self._grant.update(self.records))
        self._timer = self.create_timer(0.05, self._subscribe)

    @property
    def records(self) -> int:
        """Return how many step records the bag holds."""
        return self.counts.get(self._record_topic, 0)

    def holds(self, steps: int) -> bool:
        """Whether the bag holds a run of ``steps`` steps: every record, then QUIET seconds."""
        return self.records >= steps and time.monotonic() - self.last_write_at >= QUIET

    def _subscribe(self) -> None:
        """Subscribe to each topic of the run that has appeared; step_record last."""
        types = dict(self.get_topic_names_and_types())
        for topic, qos in self._wanted.items():
            if topic not in self._recording and types.get(topic) and \
                    topic != self._record_topic:
                self._add(topic, types[topic][0], qos)
        if self._record_topic in self._recording:  # and so every other topic with a publisher
            if len(self._recording) == len(self._wanted):
                self._timer.cancel()
            return
        present = names_in_namespace(self)
        if any(n not in present for n in self._nodes):
            return
        self._all_seen_at = self._all_seen_at or time.monotonic()
        matched = all(sub.get_publisher_count() >= 1 for sub in self._recording.values())
        if matched and time.monotonic() - self._all_seen_at >= SETTLE \
                and types.get(self._record_topic):
            self._add(self._record_topic, types[self._record_topic][0],
                      self._wanted[self._record_topic])

    def _add(self, topic: str, type_name: str, qos: QoSProfile) -> None:
        connection = self.writer.add_connection(topic, type_name, typestore=self.typestore,
                                                offered_qos_profiles=[bag_qos(qos)])
        self.counts[topic] = 0

        def write(data: bytes, connection=connection, topic=topic) -> None:
            self.writer.write(connection, time.time_ns(), data)
            self.counts[topic] += 1
            self.last_write_at = time.monotonic()
            if topic == self._record_topic:
                self._grant.update(self.counts[topic])
        deep = QoSProfile(depth=max(qos.depth, DEPTH), reliability=qos.reliability,
                          durability=qos.durability, history=qos.history)
        self._recording[topic] = self.create_subscription(
            message_class(type_name), topic, write, deep, raw=True)

    def close(self) -> None:
        """Close the bag (writes its metadata.yaml): ``ros2 bag info`` can read it."""
        if self.writer is not None:
            self.writer.close()
            self.writer = None
            meta = os.path.join(self.path, 'metadata.yaml')  # rosbags names itself there
            with open(meta) as f:
                text = f.read()
            write_text(meta, text.replace('ros_distro: rosbags',
                                          f'ros_distro: {versions()["ros_distro"]}'))
