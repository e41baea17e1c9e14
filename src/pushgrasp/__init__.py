"""pushgrasp: a robot that learns to clear cluttered tables by pushing and grasping."""

from pushgrasp.envs import register_envs

__version__ = "0.1.0"

register_envs()
