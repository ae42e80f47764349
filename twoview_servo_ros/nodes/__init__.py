"""Thin rclpy nodes and the message conversions at the boundary (``conversions``)."""
