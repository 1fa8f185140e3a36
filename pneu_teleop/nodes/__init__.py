"""The rclpy nodes: thin adapters that convert messages and call :mod:`pneu_teleop.core`."""
