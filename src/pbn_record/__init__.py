"""pbn_record: record a pbn graph (or any ROS 2 graph) to MCAP bags in rosbag2's layout, and
read, recover and report on them."""

from .msgdefs import full_text, type_hash
from .recorder import Recorder, RecorderConfig
from .writer import BagWriter

__all__ = ["BagWriter", "Recorder", "RecorderConfig", "full_text", "type_hash"]
