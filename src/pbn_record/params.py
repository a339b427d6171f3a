"""The recorder node's parameters (`recorder.*`): a frozen config, validated by pbn_ros.ros_params
(declared with their ranges and choices) like every other node's; `recorder.topics` (a string
array, which declare_config does not take) is declared beside it by the node."""

from __future__ import annotations

from dataclasses import dataclass, field

from pbn_interfaces_py.schema import build, spec, to_dict

SECTION = "recorder"
TOPICS = f"{SECTION}.topics"  # `name:pkg/msg/Type` or `name` (type discovered); none = every topic


@dataclass(frozen=True)
class RecorderParams:
    """output: the .mcap file (required); clock_mode: log time = latest /clock (sim) or reception
    time (wall); flush_period: the chunk in progress is flushed at least this often (s);
    compression of the chunks; metadata_json: a JSON object stored as the bag's `pbn` metadata."""

    output: str = ""
    clock_mode: str = field(default="sim", metadata=spec(choices=("sim", "wall"), doc="log time: /clock or reception"))
    flush_period: float = field(default=0.5, metadata=spec(lo=0.0, hi=60.0, lo_open=True, unit="s",
                                                           doc="flush the chunk in progress at least this often"))
    compression: str = field(default="zstd", metadata=spec(choices=("zstd", "lz4", "none"), doc="chunk compression"))
    metadata_json: str = "{}"


def recorder_params(output: str, clock_mode: str, topics: list[str], **more) -> dict:
    """{parameter: value} of a recorder params file (validated: ConfigError names recorder.KEY)."""
    p = build(RecorderParams, {"output": output, "clock_mode": clock_mode, **more}, SECTION)
    return {**{f"{SECTION}.{k}": v for k, v in to_dict(p).items()}, TOPICS: list(topics)}
