"""DESIGN section 3 in code: topics, types, joint name, QoS and codecs; no rclpy at import."""
