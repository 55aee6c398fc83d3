"""The bench's CAN contract: ``wastegate.dbc`` and its E2E-protected codec.

The names below are loaded on first use, so that importing a light module
of the package (``dbc.errors``) does not import the hot-path modules
``dbc.codec`` and ``dbc.e2e`` before ``harness.native.activate()`` could
serve their compiled builds.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dbc.codec import DBC_PATH, Codec, Decoded, MessageSpec, Receiver, default_codec
    from dbc.e2e import E2EStatus, SequenceCheck, crc8_j1850, e2e_crc
    from dbc.errors import (
        BenchError,
        BenchTimeoutError,
        BusSetupError,
        CodecError,
        ConfigError,
        EncodeError,
        UnknownMessageError,
    )

_WHERE = {
    "DBC_PATH": "dbc.codec",
    "Codec": "dbc.codec",
    "Decoded": "dbc.codec",
    "MessageSpec": "dbc.codec",
    "Receiver": "dbc.codec",
    "default_codec": "dbc.codec",
    "E2EStatus": "dbc.e2e",
    "SequenceCheck": "dbc.e2e",
    "crc8_j1850": "dbc.e2e",
    "e2e_crc": "dbc.e2e",
    "BenchError": "dbc.errors",
    "BenchTimeoutError": "dbc.errors",
    "BusSetupError": "dbc.errors",
    "CodecError": "dbc.errors",
    "ConfigError": "dbc.errors",
    "EncodeError": "dbc.errors",
    "UnknownMessageError": "dbc.errors",
}

__all__ = [
    "DBC_PATH",
    "BenchError",
    "BenchTimeoutError",
    "BusSetupError",
    "Codec",
    "CodecError",
    "ConfigError",
    "Decoded",
    "E2EStatus",
    "EncodeError",
    "MessageSpec",
    "Receiver",
    "SequenceCheck",
    "UnknownMessageError",
    "crc8_j1850",
    "default_codec",
    "e2e_crc",
]


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'dbc' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
