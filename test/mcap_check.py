"""Read a bag with a second reader, `mcap` + `mcap-ros2-support` (the libraries of Foxglove and
ros2 bag's MCAP plugin), and compare every message with what rosbags (the writer's library)
decodes. Importing this module needs both libraries (the callers importorskip them)."""

from __future__ import annotations

import math
from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader

from umvic_ros.bags.typestore import typestore


def plain(msg):
    """A message (rosbags dataclass or mcap_ros2 dynamic class) as nested builtins; NaN as "nan"."""
    if isinstance(msg, (bool, int, str)) or msg is None:
        return msg
    if isinstance(msg, float):
        return "nan" if math.isnan(msg) else msg
    if isinstance(msg, (bytes, bytearray)):
        return list(msg)
    if hasattr(msg, "tolist"):
        return plain(msg.tolist())
    if isinstance(msg, (list, tuple)):
        return [plain(x) for x in msg]
    fields = getattr(msg, "__dataclass_fields__", None) or getattr(msg, "__slots__", None) \
        or [k for k in vars(msg) if not k.startswith("_")]
    return {k: plain(getattr(msg, k)) for k in fields if k != "__msgtype__" and not k.isupper()}


def mcap_messages(bag: Path) -> dict[str, list[tuple[int, object, object]]]:
    """topic -> [(log time ns, decoded message, (schema, channel))] as the mcap reader gives
    them, in log-time order."""
    out: dict[str, list] = {}
    with open(next(Path(bag).glob("*.mcap")), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, msg in reader.iter_decoded_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append((message.log_time, msg, (schema, channel)))
    return out


def compare_with_rosbags(bag: Path) -> dict[str, list[tuple[int, object, object]]]:
    """Decode every message of ``bag`` with both readers and assert they agree topic by topic
    (same log times, same values, in order; ros2msg schemas, cdr encoding, offered QoS in the
    channel metadata). Returns :func:`mcap_messages` of the bag."""
    store = typestore()
    expected: dict[str, list] = {}
    with Reader(bag) as r:
        for c, t, raw in r.messages():
            expected.setdefault(c.topic, []).append((t, plain(store.deserialize_cdr(raw, c.msgtype))))
    got = mcap_messages(bag)
    assert got.keys() == expected.keys(), (sorted(got), sorted(expected))
    for topic, rows in got.items():
        for _, _, (schema, channel) in rows[:1]:
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr", topic
            assert "offered_qos_profiles" in channel.metadata, topic
        mine = sorted(((t, plain(m)) for t, m, _ in rows), key=lambda x: x[0])
        theirs = sorted(expected[topic], key=lambda x: x[0])
        assert len(mine) == len(theirs), (topic, len(mine), len(theirs))
        assert mine == theirs, topic
    return got
