"""
Flow control: each reader of the run tells the world how far it may run ahead of it.

A reader lets the world run ``window`` steps past the records it holds, renewed every ``every``
records and sent again every ``GRANT_REPEAT`` seconds (a lost grant must not hold the run).
"""

import math
import time

from rmlgs_ros.contract import GRANT_QOS, GRANT_REPEAT, RECORDED
from rmlgs_ros.conversions import grant_to_ros
from std_msgs.msg import UInt32MultiArray

# The monitor, reader 0: the record topic keeps 1000 messages.
GRANT_WINDOW, GRANT_EVERY = 500, 50
# The bag's recorder, reader 1: the step topics keep 50 messages.
BAG_READER, BAG_WINDOW, BAG_EVERY = 1, 25, 5


class Grant:
    """One reader's grant to the world, published on ``recorded`` by ``node``."""

    def __init__(self, node, reader: int = 0, window: int = GRANT_WINDOW,
                 every: int = GRANT_EVERY):
        self.reader, self.window, self.every = reader, window, every
        self._publisher = node.create_publisher(UInt32MultiArray, RECORDED, GRANT_QOS)
        self._granted, self._sent_at = -every, -math.inf

    def update(self, held: int) -> None:
        """Grant ``window`` steps past ``held`` records once ``every`` more came; else repeat."""
        now = time.monotonic()
        if held >= self._granted + self.every:
            self._granted = held
        elif now - self._sent_at < GRANT_REPEAT:
            return
        self._sent_at = now
        self._publisher.publish(grant_to_ros(self.reader, self._granted + self.window))
