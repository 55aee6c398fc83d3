"""Runtimes (simulated and real time), scenarios, metrics, recording, plots, CLI."""
