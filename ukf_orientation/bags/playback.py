"""Replaying a bag (the ``player`` node's ``bag`` back-end), without rclpy.

:class:`BagPlayback` over an opened :class:`~ukf_orientation.bags.BagReader`: the topics
to publish (:class:`PlayTopic`: the name as published, the type, and what the recording's
publisher offered where it matters), the main topic (``imu/data_raw`` if the bag has one,
else its busiest), and the messages in log-time order, looking one ahead: at speed 0
everything up to and including the next main-topic message (:meth:`~BagPlayback.next_turn`),
paced every message whose log time is due (:meth:`~BagPlayback.due`). Messages stay the
stored serialized bytes. A storage that breaks while being read ends the messages there
(what was read before it is still returned) and leaves the
:class:`~ukf_orientation.bags.BagError` in :attr:`~BagPlayback.error`.
"""
from __future__ import annotations

from typing import NamedTuple

from . import BagError, BagReader

__all__ = ["BagPlayback", "PlayTopic", "CLOCK_TOPIC", "IMU_TOPIC", "IMAGE_TYPE",
           "published_name"]

CLOCK_TOPIC = "/clock"
IMU_TOPIC = "imu/data_raw"
IMAGE_TYPE = "sensor_msgs/msg/Image"


def published_name(topic: str) -> str:
    """A bag topic's name as the player publishes it: relative to its namespace (the
    leading ``/`` dropped), except ``/clock``."""
    return topic if topic == CLOCK_TOPIC else topic.lstrip("/")


class PlayTopic(NamedTuple):
    """One topic of the bag as it is replayed."""

    topic: str              # the name in the bag
    name: str               # the name published (published_name)
    msgtype: str
    image: bool             # an Image (its own, shallower, history depth)
    best_effort: bool       # the recording's publisher offered BEST_EFFORT
    transient_local: bool   # ... TRANSIENT_LOCAL


class BagPlayback:
    """Where a replay of ``bag`` stands (see the module docstring). ``close()`` closes
    the bag."""

    def __init__(self, bag: BagReader):
        self.bag = bag
        self.topics: list[PlayTopic] = []
        for t in bag.topics:
            q = t.qos[0] if t.qos else None
            self.topics.append(PlayTopic(
                t.name, published_name(t.name), t.msgtype, t.msgtype == IMAGE_TYPE,
                q is not None and q.reliability.name == "BEST_EFFORT",
                q is not None and q.durability.name == "TRANSIENT_LOCAL"))
        busiest = max(bag.topics, key=lambda t: t.count)
        self.main = next((t.name for t in bag.topics if t.name.lstrip("/") == IMU_TOPIC),
                         busiest.name)
        self.main_type = next(t.msgtype for t in bag.topics if t.name == self.main)
        #: the bag holds /clock (replayed as it is) instead of a /clock from log times
        self.has_clock = any(t.name == CLOCK_TOPIC for t in bag.topics)
        self._iter = None
        self._peek = None
        self.exhausted = False
        #: the BagError that ended the reads (a storage damaged in the middle), or None
        self.error: BagError | None = None

    @property
    def total(self) -> int:
        return self.bag.message_count

    def rewind(self) -> None:
        """Back to the first message (a loop); not after an error."""
        self._iter = self._peek = None
        self.exhausted = self.error is not None

    def peek(self):
        """The next ``(topic, ns, bytes)``, not taken; None at the end."""
        if self._peek is None and not self.exhausted:
            if self._iter is None:
                self._iter = self.bag.messages()
            try:
                # (raises at the end when the storage holds less than metadata.yaml lists)
                self._peek = next(self._iter, None)
            except BagError as exc:
                self.error, self.exhausted = exc, True
            if self._peek is None:
                self.exhausted = True
        return self._peek

    def take(self):
        m = self.peek()
        self._peek = None
        return m

    def next_turn(self) -> list:
        """Speed 0: the messages up to and including the next main-topic one."""
        batch = []
        while (m := self.take()) is not None:
            batch.append(m)
            if m[0] == self.main:
                break
        return batch

    def due(self, stamp_ns: float) -> list:
        """Paced: the messages logged at or before ``stamp_ns`` not taken yet."""
        batch = []
        while (m := self.peek()) is not None and m[1] <= stamp_ns:
            batch.append(self.take())
        return batch

    def close(self) -> None:
        self.bag.close()
