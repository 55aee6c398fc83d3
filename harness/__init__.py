"""Runtimes (simulated and real time), scenarios, metrics, recording, plots, CLI."""

import dbc  # noqa: F401  (first: dbc.native enables the compiled hot-path modules)
