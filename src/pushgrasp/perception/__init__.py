"""Perception: the camera as data and RGB-D → orthographic heightmap maths, in pure numpy."""
