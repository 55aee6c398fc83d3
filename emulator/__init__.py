"""The plant side: actuator models, position sensor, engine, fault injection."""

import dbc  # noqa: F401  (first: dbc.native enables the compiled hot-path modules)
