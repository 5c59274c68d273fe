"""Typed errors raised at the library's boundary, before any work starts, and the typed warnings."""

from __future__ import annotations

import codecs
import threading
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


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


class NonPhysicalInertiaWarning(UserWarning):
    """An inertia's principal moments violate the triangle inequality I3 ≤ I1 + I2 (no rigid body has them).

    Only a warning: the paper's Table 2 (I_zz = 0.1) does this and every paper scenario keeps it. Shown once
    per process for each message (each vehicle; the ``"once"`` filter installed here). Silence it by class:
    ``warnings.filterwarnings("ignore", category=NonPhysicalInertiaWarning)``, or in pytest
    ``@pytest.mark.filterwarnings("ignore::quadctl.errors.NonPhysicalInertiaWarning")``.
    """


warnings.filterwarnings("once", category=NonPhysicalInertiaWarning)

#: Held by :func:`catching_warnings`: Python's ``warnings.catch_warnings`` swaps process-wide state, so two threads
#: inside it at once restore each other's filters (and a recording block swallows the other thread's warnings).
_WARNINGS_LOCK = threading.RLock()


@contextmanager
def catching_warnings(record: bool = False) -> Iterator[list[warnings.WarningMessage] | None]:
    """``warnings.catch_warnings(record=record)`` for a short block that threads flying side by side may enter
    (:func:`quadctl.experiments.common.side_by_side`): one thread at a time, so each block restores the filters it
    found. Not for a block that waits on those threads (the command line's, the reproduction's): it would hold
    them up."""
    with _WARNINGS_LOCK, warnings.catch_warnings(record=record) as caught:
        yield caught


def require(cond: bool, field: str, value: object, allowed: str) -> None:
    """Raise :class:`ConfigError` naming ``field`` unless ``cond`` holds."""
    if not cond:
        raise ConfigError(field, value, allowed)


def read_user_text(path: str | Path, field: str) -> str:
    """The text of a file the user gave (scenario, gains, campaign): UTF-8, a leading byte-order mark dropped.

    Raises :class:`ConfigError` naming ``field`` for a missing file or bytes that are not UTF-8 ("not UTF-8
    text at byte N", N counted from 0), instead of a ``UnicodeDecodeError`` traceback.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(field, str(path), "file not found")
    data = path.read_bytes()
    skip = len(codecs.BOM_UTF8) if data.startswith(codecs.BOM_UTF8) else 0
    try:
        return data[skip:].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(field, str(path), f"not UTF-8 text at byte {skip + exc.start}") from None
