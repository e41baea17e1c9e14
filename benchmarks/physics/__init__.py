"""Physics: the simulated cell's contact and pushes, and what a policy's grasps and pushes do there."""
