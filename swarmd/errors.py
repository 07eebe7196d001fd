"""Error types shared across the project.

Errors that come from the local side (a bad config, a bad CLI argument) are kept apart from
errors caused by a peer or a device (a malformed message, a corrupt serial frame).
"""


class SwarmdError(Exception):
    """Base class of every error this project raises on purpose."""


class ConfigError(SwarmdError, ValueError):
    """A configuration value or CLI argument is invalid. The message names the field and value."""

    def __init__(self, field: str, value, reason: str):
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f"{field}={value!r}: {reason}")


class RemoteProtocolError(SwarmdError):
    """A peer or device sent something that breaks the protocol (message, frame, reply)."""
