"""MCAP recordings of ROS 2 topics: schemas, writing and a per-topic census (no ROS imports).

Messages are stored as the ROS 2 middleware serialises them (``cdr`` message encoding) with ``ros2msg`` schemas
(the message definition followed by every nested definition, each after a line of 80 ``=`` and ``MSG: pkg/Type``),
the layout rosbag2 writes, so Foxglove, the ``mcap`` CLI and ``mcap_ros2`` read the files.
"""

from __future__ import annotations

import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

SEPARATOR = "=" * 80
PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
              "int64", "uint64", "string", "wstring"}
_FIELD_TYPE = re.compile(r"^([A-Za-z][\w/]*)")


class RecordingError(RuntimeError):
    """A message definition cannot be found or a recording cannot be read."""


def interface_search_paths() -> list[Path]:
    """Install prefixes that may hold ``share/<package>/msg/*.msg``: ``AMENT_PREFIX_PATH`` (a sourced ROS 2),
    then the Python environment's prefix (ROS 2 from wheels, our own message packages)."""
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    return prefixes + [Path(sys.prefix)]


def find_definition(type_name: str, prefixes: list[Path] | None = None) -> str:
    """The text of the ``.msg`` file of ``type_name`` (``pkg/msg/Type``)."""
    package, kind, name = _split(type_name)
    for prefix in prefixes if prefixes is not None else interface_search_paths():
        path = prefix / "share" / package / kind / f"{name}.{kind}"
        if path.is_file():
            return path.read_text()
    raise RecordingError(f"no definition of {type_name} under share/{package}/{kind} in "
                         f"{', '.join(str(p) for p in prefixes or interface_search_paths())}")


def _split(type_name: str) -> tuple[str, str, str]:
    parts = type_name.split("/")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise RecordingError(f"{type_name!r} is not a ROS 2 type name (pkg/msg/Type)")


def nested_types(definition: str, package: str) -> list[str]:
    """The non-primitive field types of a ``.msg`` text, as ``pkg/Type``, in order of first use."""
    found: list[str] = []
    for line in definition.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        tokens = line.split()
        if len(tokens) < 2 or "=" in tokens[1] or "=" in tokens[0]:
            continue  # a constant, or not a field
        match = _FIELD_TYPE.match(tokens[0])
        base = match.group(1) if match else tokens[0]
        if base in PRIMITIVES:
            continue
        if base == "Header":
            base = "std_msgs/Header"
        elif "/" not in base:
            base = f"{package}/{base}"
        if base not in found:
            found.append(base)
    return found


def message_schema(type_name: str, prefixes: list[Path] | None = None) -> str:
    """The ``ros2msg`` schema text of ``type_name``: its definition, then each nested definition once."""
    package, _, _ = _split(type_name)
    text = find_definition(type_name, prefixes)
    parts = [text.strip()]
    pending = nested_types(text, package)
    seen: set[str] = set()
    while pending:
        nested = pending.pop(0)
        if nested in seen:
            continue
        seen.add(nested)
        nested_text = find_definition(nested, prefixes)
        parts.append(f"{SEPARATOR}\nMSG: {nested}\n{nested_text.strip()}")
        pending.extend(t for t in nested_types(nested_text, nested.split("/")[0]) if t not in seen)
    return "\n".join(parts) + "\n"


class McapWriter:
    """Writes serialised ROS 2 messages to an MCAP file, registering a schema and a channel per topic."""

    def __init__(self, path: Path, profile: str = "ros2") -> None:
        self.path = path
        self._file: BinaryIO = open(path, "wb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile=profile, library="r1_wbc")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence = 0

    def add_topic(self, topic: str, type_name: str) -> None:
        """Register ``topic`` of ``type_name`` (``pkg/msg/Type``); raises RecordingError without a definition."""
        if topic in self._channels:
            return
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding="ros2msg", data=message_schema(type_name).encode())
        self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding="cdr",
                                                              schema_id=self._schemas[type_name])

    def has_topic(self, topic: str) -> bool:
        return topic in self._channels

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        self._sequence += 1
        self._writer.add_message(channel_id=self._channels[topic], log_time=log_time_ns, data=data,
                                 publish_time=publish_time_ns if publish_time_ns is not None else log_time_ns,
                                 sequence=self._sequence)

    def close(self) -> None:
        self._writer.finish()
        self._file.close()


@dataclass(frozen=True)
class TopicCensus:
    """One topic of a recording: type, message count and mean rate (Hz) between its first and last message."""

    topic: str
    type_name: str
    messages: int
    rate_hz: float


def census(path: Path) -> dict[str, TopicCensus]:
    """Per-topic counts and rates of an MCAP recording, read from its summary (or a full scan without one)."""
    try:
        with open(path, "rb") as stream:
            reader = make_reader(stream)
            first: dict[int, int] = {}
            last: dict[int, int] = {}
            counts: dict[int, int] = {}
            channels = {}
            for schema, channel, message in reader.iter_messages():
                channels[channel.id] = (channel.topic, schema.name if schema else "")
                first.setdefault(channel.id, message.log_time)
                last[channel.id] = message.log_time
                counts[channel.id] = counts.get(channel.id, 0) + 1
    except Exception as exc:  # the mcap reader raises its own and struct errors on damaged files
        raise RecordingError(f"{path}: not a readable MCAP file: {exc}") from exc
    result = {}
    for channel_id, (topic, type_name) in channels.items():
        span = (last[channel_id] - first[channel_id]) * 1e-9
        rate = (counts[channel_id] - 1) / span if span > 0 else 0.0
        result[topic] = TopicCensus(topic, type_name, counts[channel_id], rate)
    return dict(sorted(result.items()))
