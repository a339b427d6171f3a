"""pbn_record.reader.recover on odd input (issue 17): a schemaless channel, QoS metadata that does
not parse, a schema that is not UTF-8; never an empty "complete" bag, never an existing bag
overwritten without force. Through `pbn bag recover` (in-process main), as a user meets them."""

from __future__ import annotations

from pathlib import Path

import pytest

from pbn.cli import main
from pbn_record.reader import BagError, recover, scan


def _torn(path: Path, *, schema_id_zero=False, qos="", schema=b"string data") -> Path:
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        sid = 0 if schema_id_zero else w.register_schema(name="std_msgs/msg/String", encoding="ros2msg", data=schema)
        cid = w.register_channel(topic="/chatter", message_encoding="cdr", schema_id=sid,
                                 metadata={"offered_qos_profiles": qos, "topic_type_hash": ""})
        for i in range(3):
            w.add_message(channel_id=cid, log_time=i, data=b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00", publish_time=i,
                          sequence=i)
        w.finish()
    return path


@pytest.mark.parametrize(("kw", "code", "text", "messages"), [
    ({"schema_id_zero": True}, 1, "/chatter: no schema (a schemaless channel", None),
    ({"qos": "- {history: [unclosed"}, 0, "offered_qos_profiles metadata does not parse; written without it", 3),
    ({"qos": "just a string"}, 0, "offered_qos_profiles metadata does not parse", 3),
    ({"schema": b"\xff\xfe not utf-8"}, 0, "its schema is not UTF-8 text; the installed definition", 3),
], ids=["schemaless", "bad-qos-yaml", "qos-not-a-list", "non-utf8-schema"])
def test_bag_recover_of_odd_channels_is_a_message_and_never_an_empty_complete_bag(tmp_path, capsys, kw, code, text,
                                                                                   messages):
    src, dst = _torn(tmp_path / "src.mcap", **kw), tmp_path / "r.mcap"
    assert main(["bag", "recover", str(src), "-o", str(dst)]) == code
    cap = capsys.readouterr()
    assert text in cap.err and "Traceback" not in cap.err
    if messages is None:
        assert not dst.exists() and [p.name for p in tmp_path.iterdir()] == ["src.mcap"]
    else:
        s = scan(dst)
        assert s.complete and len(s.messages) == messages and s.topic_types() == {"/chatter": "std_msgs/msg/String"}
        assert "recovered 3 messages on 1 topics" in cap.out


def test_recover_never_replaces_an_existing_file_without_force(tmp_path):
    src, dst = _torn(tmp_path / "src.mcap"), tmp_path / "r.mcap"
    dst.write_bytes(b"keep")
    with pytest.raises(BagError, match="the file exists; pass --force"):
        recover(src, dst)
    assert dst.read_bytes() == b"keep"
    assert recover(src, dst, force=True).recovered == (3, 1) and scan(dst).complete
