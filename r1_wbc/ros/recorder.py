"""``r1-wbc record``: record every topic on the ROS graph to an MCAP file (:mod:`r1_wbc.records.recording`).

Topics are discovered every ``DISCOVERY_PERIOD`` seconds, so those that appear later are recorded from then on.
Subscriptions take the serialised message (no deserialisation): reliable unless a publisher of the topic is
best-effort; transient-local where every publisher is (``/tf_static``, ``/robot_description``: their one message
was sent before the recorder saw the topic), else volatile; deep queues. A topic whose definition cannot be found
is logged once and skipped.
"""

from __future__ import annotations

import importlib
import time
from pathlib import Path

from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from r1_wbc.records.recording import McapWriter, RecordingError

DISCOVERY_PERIOD = 0.5  # s
QUEUE_DEPTH = 1000


def message_class(type_name: str) -> type:
    """The Python class of ``pkg/msg/Type`` (imported from the module ``pkg.msg``)."""
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


class RecorderNode(Node):
    """Subscribes to every topic (or those in ``topics``) and writes what arrives to ``path`` (``context``: the
    rclpy context of the node, the default one if ``None``)."""

    def __init__(self, path: Path, topics: list[str] | None = None, context: Context | None = None) -> None:
        super().__init__("r1_wbc_recorder", context=context)
        self.path = path
        self.only = set(topics) if topics else None
        self.writer = McapWriter(path)
        self.messages = 0
        self._skipped: set[str] = set()
        self._recorded: dict[str, object] = {}
        self.create_timer(DISCOVERY_PERIOD, self._discover)
        self._discover()
        self.get_logger().info(f"recording {'every topic' if self.only is None else ', '.join(sorted(self.only))} "
                               f"to {path}")

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recorded or topic in self._skipped or (self.only and topic not in self.only):
                continue
            if len(types) != 1:
                self._skip(topic, f"published with several types {types}")
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            try:
                message_type = message_class(types[0])
                self.writer.add_topic(topic, types[0])
            except (RecordingError, AttributeError, ModuleNotFoundError, ValueError) as exc:
                self._skip(topic, str(exc))
                continue
            best_effort = any(p.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for p in publishers)
            latched = all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
            qos = QoSProfile(depth=QUEUE_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                             else ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
            self._recorded[topic] = self.create_subscription(
                message_type, topic, lambda data, t=topic: self._on_message(t, data), qos, raw=True)

    def _skip(self, topic: str, why: str) -> None:
        self._skipped.add(topic)
        self.get_logger().warning(f"not recording {topic}: {why}")

    def _on_message(self, topic: str, data: bytes) -> None:
        self.writer.write(topic, data, time.time_ns())
        self.messages += 1

    def stop(self) -> None:
        """Finish the MCAP file (its summary and index are written here)."""
        self.writer.close()
        self.get_logger().info(f"wrote {self.messages} messages on {len(self._recorded)} topics to {self.path}")
