"""The ROS 2 runtime shared by pbn's nodes: node helpers (publishers and subscriptions under the
topic contract, the executor, signal handling), typed parameters from the config dataclasses,
the message conversions (`msgs`: units are converted here and nowhere else), raw takes, and the
component container of `graph.compose`.

This is the only layer below the nodes that imports rclpy; the cores never import it.
"""
