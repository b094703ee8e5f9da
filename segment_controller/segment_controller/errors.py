"""Errors of segment_controller."""


class ParameterError(ValueError):
    """A parameter with a bad value; the message names the parameter."""

    def __init__(self, name: str, value, reason: str) -> None:
        self.name = name
        self.value = value
        self.reason = reason
        super().__init__(f"invalid parameter {name}={value!r}: {reason}")
