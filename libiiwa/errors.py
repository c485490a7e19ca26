"""One exception hierarchy for everything the client can report.

    IiwaError
    ├── InvalidArgument                     an argument failed validation; nothing was sent
    │   (also ValueError and AssertionError)
    ├── LinkError (also ConnectionError)    the link to the cabinet is unusable
    │   ├── LinkClosed                      the peer closed the connection (possibly mid-frame)
    │   ├── LinkTimeout (also TimeoutError) no complete reply within the timeout
    │   └── PeerRefused                     a peer not on the allow-list tried to connect
    ├── ProtocolError                       bytes that are not a valid frame
    │   └── FrameSizeError (also ValueError)
    └── CommandRejected                     the cabinet answered with status 0
"""

from __future__ import annotations

__all__ = [
    "IiwaError", "InvalidArgument", "LinkError", "LinkClosed", "LinkTimeout", "PeerRefused",
    "ProtocolError", "FrameSizeError", "CommandRejected",
]


class IiwaError(Exception):
    """Root of every error raised by libiiwa."""


class InvalidArgument(IiwaError, ValueError, AssertionError):
    """An argument is out of its valid range; the message names it and the range.

    Also an AssertionError, because the original API asserted its arguments: a script written
    for it that catches AssertionError keeps working (the check itself never uses ``assert``).
    """


class LinkError(IiwaError, ConnectionError):
    """The connection to the cabinet cannot carry frames any more."""


class LinkClosed(LinkError):
    """The peer closed the connection."""


class LinkTimeout(LinkError, TimeoutError):
    """No complete frame arrived within the configured timeout.

    The link is closed afterwards: a late reply would otherwise be taken for the answer to the
    next request.
    """


class PeerRefused(LinkError):
    """A connecting peer was not on the allow-list."""


class ProtocolError(IiwaError):
    """Bytes on the wire do not form a valid frame."""


class FrameSizeError(ProtocolError, ValueError):
    """A frame has the wrong number of bytes for its kind and precision."""


class CommandRejected(IiwaError):
    """The cabinet refused a command (status 0 in its reply).

    ``error`` is the cabinet's last-error code after the reply. That code is sticky, so
    ``is_new`` tells whether it changed with this reply; when it did not, the cabinet refused
    without setting a code (not ready to move, unsupported combination, ...) or repeated the
    previous error, and ``error`` may describe an earlier failure.
    """

    def __init__(self, command: int, error: int, is_new: bool, detail: str = "") -> None:
        from .protocol import Command, Error  # late import: protocol imports this module

        try:
            self.command = Command(int(command))
        except ValueError:
            self.command = int(command)
        try:
            self.error = Error(int(error))
        except ValueError:
            self.error = int(error)
        self.is_new = bool(is_new)
        name = getattr(self.command, "name", str(self.command))
        code = getattr(self.error, "name", str(self.error))
        freshness = ("set by this command" if self.is_new else
                     "unchanged: this command repeated it, or refused without a code and it is older")
        message = f"cabinet refused {name} ({int(command)}): last error {code} ({int(error)}), {freshness}"
        if detail:
            message += f"; {detail}"
        super().__init__(message)
