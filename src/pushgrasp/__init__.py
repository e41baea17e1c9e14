"""pushgrasp: a robot that learns to clear cluttered tables by pushing and grasping."""

__version__ = "0.1.0"
