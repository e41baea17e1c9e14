"""Action drawings and GIFs are written and show the action."""

import numpy as np
from PIL import Image

from pushgrasp.evaluation.pictures import GRASP_COLOR, PUSH_COLOR, draw_action, save_gif


def test_push_arrow_and_grasp_bar_are_drawn(tmp_path):
    hm = np.zeros((112, 112, 3), np.uint8)
    push = np.asarray(draw_action(hm, 0, 0, 56, 20, 0.004, scale=2))
    assert push.shape == (224, 224, 3)
    # Rotation 0 pushes along +x, i.e. to the right along the row: the arrow lies right of the start.
    row = 2 * 56 + 1
    assert (push[row - 1 : row + 2, 60:90] == PUSH_COLOR).all(axis=-1).any()
    assert not (push[:, :30] == PUSH_COLOR).all(axis=-1)[: row - 10].any()
    grasp = np.asarray(draw_action(hm, 1, 4, 56, 56, 0.004, scale=2))
    assert (grasp == GRASP_COLOR).all(axis=-1).sum() > 20
    path = save_gif([Image.fromarray(push), Image.fromarray(grasp)], tmp_path / "a" / "ep.gif")
    assert path.stat().st_size > 0
    with Image.open(path) as gif:
        assert gif.n_frames == 2
