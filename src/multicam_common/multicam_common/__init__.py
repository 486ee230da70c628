"""multicam_common: what every multicam package shares (docs/architecture.md).

``names``, ``units`` and ``topics`` (the shared names), ``record`` (the one run record),
``errors``, ``messages`` (decoding a message of rclpy or of rosbags), ``sync`` (frames by
stamp); ``ros/`` is the node kit that needs rclpy (parameters, readiness, diagnostics,
QoS, runtime, message building). Nothing here imports another multicam package.
"""
