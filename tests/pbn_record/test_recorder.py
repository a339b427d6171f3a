"""The recorder core: log and publish times, clock modes, flushing, config errors."""

from __future__ import annotations

import pytest

from pbn_interfaces_py.errors import ConfigError
from pbn_record.reader import open_bag
from pbn_record.recorder import Recorder, RecorderConfig, cdr_time_ns


def _clock(ns: int) -> bytes:
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock

    c = Clock()
    c.clock.sec, c.clock.nanosec = divmod(ns, 1_000_000_000)
    return serialize_message(c)


def test_cdr_time_is_read_from_the_leading_stamp():
    assert cdr_time_ns(_clock(12_345_678_901)) == 12_345_678_901
    assert cdr_time_ns(b"\x00\x01") is None


def test_sim_clock_log_times_follow_clock_and_publish_times_the_source(tmp_path):
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Empty

    rec = Recorder(RecorderConfig(str(tmp_path / "a.mcap"), clock_mode="sim"), {"k": "v"})
    rec.add_topic("/clock", "rosgraph_msgs/msg/Clock")
    rec.add_topic("/e", "std_msgs/msg/Empty")
    e = serialize_message(Empty())
    rec.on_message("/e", e, received_ns=10, source_ns=5)  # before any /clock: log time 0
    rec.on_message("/clock", _clock(2_000_000), received_ns=11, source_ns=6)
    rec.on_message("/e", e, received_ns=12, source_ns=7)
    rec.on_message("/clock", _clock(1_000_000), received_ns=13, source_ns=8)  # sim time never goes back
    rec.on_message("/e", e, received_ns=14, source_ns=0)  # no source time: the reception time
    rec.close()
    raw = open_bag(tmp_path / "a.mcap").raw("/e")
    assert [(m.log_time, m.publish_time) for m in raw] == [(0, 5), (2_000_000, 7), (2_000_000, 14)]
    assert [m.sequence for m in raw] == [1, 2, 3]
    assert open_bag(tmp_path / "a.mcap").metadata["pbn"] == {"k": "v"}


def test_wall_clock_log_time_is_the_reception_time(tmp_path):
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Empty

    rec = Recorder(RecorderConfig(str(tmp_path / "w.mcap"), clock_mode="wall"))
    rec.add_topic("/e", "std_msgs/msg/Empty")
    rec.on_message("/e", serialize_message(Empty()), received_ns=1_000, source_ns=900)
    rec.close()
    assert [(m.log_time, m.publish_time) for m in open_bag(tmp_path / "w.mcap").raw("/e")] == [(1_000, 900)]


def test_flushes_once_per_period(tmp_path):
    rec = Recorder(RecorderConfig(str(tmp_path / "f.mcap"), flush_period=0.5))
    s = 1_000_000_000
    flushed = [rec.tick(int(t * s)) for t in (0.0, 0.2, 0.49, 0.5, 0.7, 1.0, 1.01)]
    assert flushed == [False, False, False, True, False, True, False]
    rec.close()


@pytest.mark.parametrize("kw, key", [({"clock_mode": "ros"}, "clock_mode"), ({"flush_period": 0}, "flush_period"),
                                     ({"output": ""}, "output")])
def test_bad_config_names_the_key(tmp_path, kw, key):
    args = {"output": str(tmp_path / "x.mcap"), **kw}
    with pytest.raises(ConfigError, match=f"'{key}'"):
        RecorderConfig(**args)


def test_bad_compression_names_the_choices(tmp_path):
    with pytest.raises(ConfigError, match="zstd | lz4 | none"):
        Recorder(RecorderConfig(str(tmp_path / "x.mcap"), compression="gzip"))
