"""A live view without any ROS GUI: the graph's topics on a Foxglove WebSocket server.

`pbn run --foxglove [HOST:PORT]` starts `python -m pbn_foxglove` (its own process, like the
recorder) which serves every recorded topic of the contract (`topics.RECORDED`) as a Foxglove
channel: the exact CDR bytes a subscriber receives, with the `ros2msg` schema text the bags hold
(`pbn_record.msgdefs`). The pure parts: `endpoint` (HOST:PORT, loopback or not, port free),
`channels` (contract topic -> channel spec, log time), `bridge` (channels, latched re-sends,
which topics a viewer wants; foxglove-sdk, no rclpy). `node` is the thin rclpy adapter.
"""
