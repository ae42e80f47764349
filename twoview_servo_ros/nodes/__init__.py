"""Thin rclpy nodes and the message conversions at the boundary (``conversions``)."""
from .. import one_blas_thread

one_blas_thread()  # before any node module imports numpy
