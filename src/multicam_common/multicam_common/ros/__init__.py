"""The ROS node plumbing every multicam node uses (needs rclpy): parameters, QoS,
main() and bad-input guarding, and building messages from arrays."""
