"""The bench's CAN contract: ``wastegate.dbc`` and its E2E-protected codec."""

from dbc import native

# before anything imports a hot-path module: the compiled builds, if they match their source
native.activate()

from dbc.codec import DBC_PATH, Codec, Decoded, MessageSpec, Receiver, default_codec  # noqa: E402
from dbc.e2e import E2EStatus, SequenceCheck, crc8_j1850, e2e_crc  # noqa: E402
from dbc.errors import (  # noqa: E402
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
