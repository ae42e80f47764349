"""Thin rclpy nodes and the message conversions at the boundary (``conversions``)."""
import os

# The nodes' numpy work is small matrices (the RANSAC fits): one BLAS thread each. A thread
# pool per node process spins on the cores the other nodes need (two synthetic loops side by
# side ran 9x slower with one pool each). Set before numpy is imported; the environment wins.
for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS'):
    os.environ.setdefault(_var, '1')
