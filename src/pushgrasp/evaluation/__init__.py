"""Evaluation: VPG's metrics, rollouts, protocols, reports, plots and pictures."""
