"""The one study runner: agents trained on one budget and seeds, evaluated on the same scenes, tabulated
(:mod:`~pushgrasp.study.compare`, ``pushgrasp compare``), and the paper's study on it
(:mod:`~pushgrasp.study.paper`, ``pushgrasp study``) with its store and tables."""
