"""Experiment runner, offline closed-loop simulator, analysis and report."""
