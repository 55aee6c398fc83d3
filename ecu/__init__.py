"""The controller side: observers, control laws, features, diagnostics, modes."""

import dbc  # noqa: F401  (first: dbc.native enables the compiled hot-path modules)
