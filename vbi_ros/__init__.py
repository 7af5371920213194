"""vbi_ros: bridge entry/exit detection from two axle accelerometers (paper: spatially synchronised subtraction + cross-correlation)."""

__version__ = "0.1.0"
