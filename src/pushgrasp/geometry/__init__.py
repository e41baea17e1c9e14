"""Pure geometry shared by the simulator, perception and the real work cell (no simulator, no torch)."""

from pushgrasp.geometry.workspace import VPG_WORKSPACE, Workspace, resolution_for_shape

__all__ = ["VPG_WORKSPACE", "Workspace", "resolution_for_shape"]
