"""Perception: the camera as data, RGB-D → orthographic heightmap maths and the action masks heightmaps give, in
pure numpy."""
