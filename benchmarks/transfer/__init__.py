"""Transfer: a policy across held-out appearances, on the fake real cell, and the real-robot path soaked."""
