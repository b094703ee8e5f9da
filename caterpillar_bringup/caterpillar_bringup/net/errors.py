"""Errors of the network layer: simulated hosts, fault injection, system tools."""


class NetError(RuntimeError):
    """Simulated hosts cannot be made or used; the message says what is missing and how to get it."""
