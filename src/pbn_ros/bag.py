"""A bag's messages as ROS message objects: the CDR bytes that `pbn_record.reader` reads,
deserialised with rclpy (the reader itself stays free of ROS)."""

from __future__ import annotations

from pbn_interfaces_py.topics import Topic

from .msgs import msg_class


def decoded(bag, topic: str) -> list[tuple[int, object]]:
    """(log time ns, message) of a topic of a `pbn_record.reader.Bag`, in file order; [] if absent."""
    from rclpy.serialization import deserialize_message

    typ = bag.topics.get(topic)
    if typ is None:
        return []
    cls = msg_class(Topic(topic, typ))
    return [(m.log_time, deserialize_message(m.data, cls)) for m in bag.raw(topic)]
