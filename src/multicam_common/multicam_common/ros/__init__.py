"""The node kit every multicam node uses (needs rclpy): a parameter table, the start
handshake (readiness), /diagnostics, bad-input guarding, QoS, the executor and main(), and
building messages from arrays."""
