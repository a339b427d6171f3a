"""Real EM-tracker sources for the tracker role: OpenIGTLink (PLUS, 3D Slicer, NDI via PLUS) and
NDI Aurora/Polaris directly. Each publishes /pbn/tip_pose like the simulated `pbn_sim.tracker_node`.

Pure cores (no rclpy): `config` (parameters), `convert` (4x4 sensor transform -> world tip pose),
`five_dof` (the roll of a 5-DOF sensor), `source` (repeat / stale / bad-frame bookkeeping),
`igtl_source`, `ndi_source` (the polling logic). Nodes: `igtl_node`, `ndi_node`.

The reverse direction, for the surgeon's view: `slicer_config`, `slicer_sink` (pure core) and
`slicer_node` stream the tip pose and the reference path to 3D Slicer over OpenIGTLink.
"""
