"""Errors of the live tools."""


class BridgeError(RuntimeError):
    """The Foxglove bridge cannot start or a call through it failed; the message says why."""
