"""Speed: what the simulator, replay, learning steps, the demo and Ray cost; calibration's accuracy."""
