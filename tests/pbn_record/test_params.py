"""The recorder node's parameters: validated, typed and bounded like every node's, errors naming
`recorder.KEY`."""

from __future__ import annotations

import pytest

from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.schema import build
from pbn_record.params import TOPICS, RecorderParams, recorder_params


def test_params_file_of_pbn_run():
    p = recorder_params("/tmp/x.mcap", "wall", ["/a:std_msgs/msg/Empty"], metadata_json='{"k": 1}')
    assert p == {"recorder.output": "/tmp/x.mcap", "recorder.clock_mode": "wall", "recorder.flush_period": 0.5,
                 "recorder.compression": "zstd", "recorder.metadata_json": '{"k": 1}',
                 TOPICS: ["/a:std_msgs/msg/Empty"]}


@pytest.mark.parametrize("key, value, allowed", [
    ("clock_mode", "ros", "one of 'sim', 'wall'"),
    ("flush_period", 0.0, "0 < value <= 60 s"),
    ("flush_period", "fast", "a number"),
    ("compression", "gzip", "one of 'zstd', 'lz4', 'none'"),
    ("chunk", 1, "known keys of 'recorder'"),
])
def test_bad_values_name_the_parameter(key, value, allowed):
    with pytest.raises(ConfigError) as exc:
        build(RecorderParams, {key: value}, "recorder")
    assert exc.value.key == f"recorder.{key}" and allowed in exc.value.allowed, str(exc.value)


@pytest.mark.parametrize("params, key", [
    (RecorderParams(), "recorder.output"),
    (RecorderParams(output="x.mcap", metadata_json="{nope"), "recorder.metadata_json"),
    (RecorderParams(output="x.mcap", metadata_json="[1]"), "recorder.metadata_json"),
])
def test_the_node_refuses_a_missing_output_or_bad_metadata(params, key):
    from pbn_record.node import recorder_config

    with pytest.raises(ConfigError) as exc:
        recorder_config(params)
    assert exc.value.key == key


def test_metadata_values_become_strings(tmp_path):
    from pbn_record.node import recorder_config

    cfg, meta = recorder_config(RecorderParams(output=str(tmp_path / "x.mcap"), metadata_json='{"a": "b", "n": [1]}'))
    assert cfg.output.endswith("x.mcap") and cfg.clock_mode == "sim" and meta == {"a": "b", "n": "[1]"}
