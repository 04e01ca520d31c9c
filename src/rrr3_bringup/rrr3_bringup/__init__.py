"""Experiment runner, MCAP recorder, playback, offline closed-loop simulator, analysis and report."""
