"""The bench's error hierarchy.

::

    VsisError
     ├── ConfigError(VsisError, ValueError)      bad configuration: key path, expectation, value
     ├── ProtocolError(VsisError, ValueError)    the DBC contract is broken or a frame cannot be encoded
     │    └── EncodeError                        a value outside its signal's range (strict encode)
     ├── BusLoadError(VsisError)                 a bus over its load budget
     ├── BusError(VsisError, OSError)            opening or using a CAN bus failed (wraps can.CanError)
     ├── NodeError(VsisError, RuntimeError)      a node died, timed out waiting for peers, or misbehaved
     ├── TrimError(VsisError, ValueError)        no trim exists at the requested condition
     └── InputFileError(VsisError, ValueError)   a log or recording file is malformed (names the record)

Foreign exceptions are wrapped at the adapter boundary with ``raise ... from err``. The CLI prints
``error: <message>`` for any :class:`VsisError` and exits non-zero (``--debug`` for the traceback).
"""

from __future__ import annotations

class VsisError(Exception):
    """Base of every error the bench raises on purpose."""


class ConfigError(VsisError, ValueError):
    """Bad configuration: the message names the key path, what was expected and what came in."""

    def __init__(self, path: str, message: str) -> None:
        self.path = path
        self.detail = message
        super().__init__(f"{path}: {message}" if path else message)


class ProtocolError(VsisError, ValueError):
    """The DBC contract is broken, or a frame does not fit it."""


class EncodeError(ProtocolError):
    """A signal value outside its DBC range: strict encoding refuses it."""


class BusLoadError(VsisError):
    """A bus configuration exceeds its load budget."""


class BusError(VsisError, OSError):
    """Opening or using a CAN bus failed."""


class NodeError(VsisError, RuntimeError):
    """A bench node died, timed out waiting for its peers, or misbehaved."""


class TrimError(VsisError, ValueError):
    """No trimmed flight exists at the requested condition."""


class InputFileError(VsisError, ValueError):
    """A recording or log file is malformed; the message names the file and record."""
