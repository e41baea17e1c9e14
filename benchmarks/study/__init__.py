"""The paper study: its units, tables, plots, spreads over seeds, and whether two sets of runs learn alike."""
