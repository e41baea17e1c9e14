"""Fusing heightmaps from several cameras: max height, mean colour over the views that saw a cell."""

import numpy as np
import pytest

from pushgrasp.geometry.workspace import Workspace
from pushgrasp.perception.camera import dual_view_rig
from pushgrasp.perception.heightmap import fuse_heightmaps
from pushgrasp.sim.camera_render import heightmap_from_camera, render_orthographic_heightmap
from pushgrasp.sim.workcell import WorkCell, WorkCellConfig


def test_max_height_and_mean_colour_of_seeing_views():
    a_color = np.zeros((2, 2, 3), np.uint8)
    b_color = np.zeros((2, 2, 3), np.uint8)
    a_depth = np.zeros((2, 2), np.float32)
    b_depth = np.zeros((2, 2), np.float32)
    a_color[0, 0], b_color[0, 0] = (100, 0, 0), (200, 50, 0)  # both saw it
    a_depth[0, 0], b_depth[0, 0] = 0.02, 0.05
    a_color[0, 1], a_depth[0, 1] = (10, 20, 30), 0.01  # only a saw it
    color, depth = fuse_heightmaps([(a_color, a_depth), (b_color, b_depth)])
    assert depth[0, 0] == pytest.approx(0.05) and depth[0, 1] == pytest.approx(0.01)
    assert tuple(color[0, 0]) == (150, 25, 0)
    assert tuple(color[0, 1]) == (10, 20, 30)
    assert tuple(color[1, 1]) == (0, 0, 0) and depth[1, 1] == 0


def test_bad_views_are_rejected():
    with pytest.raises(ValueError, match="at least one"):
        fuse_heightmaps([])
    with pytest.raises(ValueError, match="one shape"):
        fuse_heightmaps([(np.zeros((2, 2, 3)), np.zeros((2, 2))), (np.zeros((3, 3, 3)), np.zeros((3, 3)))])
    with pytest.raises(ValueError, match="separation"):
        dual_view_rig(Workspace(), separation=0)


def test_rig_heightmap_agrees_with_the_top_down_render():
    cell = WorkCell(WorkCellConfig(resolution=0.004, heightmap_source="rig"))
    try:
        cell.reset_scene(np.random.default_rng(2), num_objects=5)
        rig_color, rig_depth = cell.observe()
        _, ortho = render_orthographic_heightmap(cell.client, cell.workspace)
        views = [heightmap_from_camera(cell.client, camera, cell.workspace) for camera in cell.rig]
    finally:
        cell.close()
    occupied = (ortho > 0.005) & (rig_depth > 0.005)
    assert occupied.sum() > 50
    assert np.median(np.abs(rig_depth - ortho)[occupied]) < 0.002
    for _, depth in views:
        assert (rig_depth >= depth).all()
    # Together the two cameras see at least as much of the table as either one.
    seen = (rig_color.max(axis=-1) > 0).sum()
    assert all(seen >= (color.max(axis=-1) > 0).sum() for color, _ in views)
