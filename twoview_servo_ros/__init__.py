"""Switching epipolar/homography visual control (Lopez-Nicolas, Guerrero, Sagues, 2010)."""

__version__ = '0.1.0'
