"""Typed errors raised at the library's boundary, before any work starts."""

from __future__ import annotations


class QuadctlError(Exception):
    """Base class of every error quadctl raises on purpose."""


class ConfigError(QuadctlError, ValueError):
    """An input (scenario file, parameter, gain, argument) is invalid.

    The message names the field and the allowed range, e.g. ``plant.mass = -1.0: must be > 0 kg``.
    """

    def __init__(self, field: str, value: object, allowed: str) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field} = {value!r}: {allowed}")


def require(cond: bool, field: str, value: object, allowed: str) -> None:
    """Raise :class:`ConfigError` naming ``field`` unless ``cond`` holds."""
    if not cond:
        raise ConfigError(field, value, allowed)
