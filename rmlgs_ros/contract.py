"""
The wire contract of RMLGS: every topic's name, message type and QoS, in one place.

Nothing else spells a topic; names are relative, so namespaces and remapping work. The step
loop's messages are in docs/architecture.md, the layouts of the arrays in ``conversions``.
"""

from __future__ import annotations

from typing import Optional

from geometry_msgs.msg import PoseArray, TwistStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rmlgs_ros.core.roles import ALL_LCS, FLAT, MOVERS
from std_msgs.msg import Float64MultiArray, Int32MultiArray, String, UInt32MultiArray

# The bucket brigade's payment, from the acting LCS's winner to LCS-C's: Float64MultiArray
# [step, amount] (the bid that winner paid).
PAYMENT = 'lcs_c/payment'

OBSERVATION = 'observation'
WORLD_STATE = 'world_state'
EPISODE = 'episode'
STEP_DONE = 'step_done'
STEP_RECORD = 'step_record'
APPLIED = 'applied'  # what the world applied in a step; the trainer puts it in the record
PERFORMANCE = 'performance'
PERFORMANCE_DATA = 'performance_data'
# Each reader of the supervisor grants the world how far it may run ahead (supervisor/grants.py).
RECORDED = 'recorded'
GRANT_REPEAT = 1.0  # seconds: a reader sends its last grant again (one lost would hold the run)


def lcs_topic(lcs: str, what: str) -> str:
    """Return one LCS's topic: ``input``, ``action``, ``reward``, ``cmd_move``, ``population``."""
    return f'{lcs}/{what}'


def _qos(depth: int, durability=DurabilityPolicy.VOLATILE) -> QoSProfile:
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE, durability=durability,
                      history=HistoryPolicy.KEEP_LAST)


STEP_QOS = _qos(50)
# The trainer's figures are kept for a late subscriber: its last line comes after the last step.
STATUS_QOS = _qos(10, DurabilityPolicy.TRANSIENT_LOCAL)
# Records are kept for a late subscriber: one that matched after step 0 still gets every step.
RECORD_QOS = _qos(1000, DurabilityPolicy.TRANSIENT_LOCAL)
# Episode events too: a restarted trainer still counts an episode that ended while it was down.
EVENT_QOS = _qos(100, DurabilityPolicy.TRANSIENT_LOCAL)
# The latest grants of each reader, kept for a restarted world (deep enough that the grants of
# several readers, arriving at once, are all kept).
GRANT_QOS = _qos(100, DurabilityPolicy.TRANSIENT_LOCAL)


def topics() -> dict:
    """Return every topic of a run, either architecture: ``{name: (message type, QoS)}``."""
    table = {
        OBSERVATION: (UInt32MultiArray, STEP_QOS),
        WORLD_STATE: (PoseArray, STEP_QOS),
        APPLIED: (Int32MultiArray, STEP_QOS),
        EPISODE: (UInt32MultiArray, EVENT_QOS),
        STEP_DONE: (UInt32MultiArray, RECORD_QOS),
        STEP_RECORD: (String, RECORD_QOS),
        PERFORMANCE: (String, STATUS_QOS),
        PERFORMANCE_DATA: (Float64MultiArray, STATUS_QOS),
        RECORDED: (UInt32MultiArray, GRANT_QOS),
    }
    for lcs in ALL_LCS:
        table[lcs_topic(lcs, 'action')] = (UInt32MultiArray, STEP_QOS)
        table[lcs_topic(lcs, 'reward')] = (Float64MultiArray, STEP_QOS)
        if lcs in MOVERS:
            table[lcs_topic(lcs, 'input')] = (UInt32MultiArray, STEP_QOS)
        if lcs in (*MOVERS, FLAT):
            table[lcs_topic(lcs, 'cmd_move')] = (TwistStamped, STEP_QOS)
    table[PAYMENT] = (Float64MultiArray, STEP_QOS)
    for lcs in ALL_LCS:  # off the step's path, kept for a late subscriber
        table[lcs_topic(lcs, 'population')] = (Float64MultiArray, EVENT_QOS)
    return table


TOPICS = topics()


def advertise(node, name: str, topic: Optional[str] = None):
    """Create ``node``'s publisher of contract topic ``name`` (on ``topic``, e.g. ``~/action``)."""
    msg_type, qos = TOPICS[name]
    return node.create_publisher(msg_type, topic or name, qos)


def subscribe(node, name: str, callback, topic: Optional[str] = None):
    """Create ``node``'s subscription to contract topic ``name`` (on ``topic`` if given)."""
    msg_type, qos = TOPICS[name]
    return node.create_subscription(msg_type, topic or name, callback, qos)
