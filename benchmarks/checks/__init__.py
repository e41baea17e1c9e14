"""Checks: how the command line handles bad input, and whether a change keeps behaviour the same."""
