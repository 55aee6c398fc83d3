"""The bench's CAN contract: ``wastegate.dbc`` and its E2E-protected codec."""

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
