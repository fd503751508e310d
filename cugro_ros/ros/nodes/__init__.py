"""Thin rclpy nodes: they translate between topics/parameters and `cugro_ros.core` / `cugro_ros.runs`."""
