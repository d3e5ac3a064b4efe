"""The one exception tree of fabricate.

Every error a user can cause derives from :class:`FabricateError`; the CLI
prints its message as one line and exits with :attr:`FabricateError.exit_code`.
Anything else escaping the library is a bug.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class FabricateError(Exception):
    """Base of every error fabricate raises on purpose."""

    exit_code = 2


class SpecError(FabricateError):
    """The spec is malformed: the message names the key, rule or position."""


class ProfileError(FabricateError):
    """A printer profile is unknown or malformed."""


class GeometryError(FabricateError):
    """The built geometry is not printable (wraps manifold3d's status or a failed check)."""

    exit_code = 3


class TooLarge(GeometryError):
    """The model does not fit the build volume; ``size`` (3,) float64 is its size in mm."""

    def __init__(self, message: str, size) -> None:
        super().__init__(message)
        self.size = size


def closest(word: str, choices: Iterable[str]) -> str:
    """Return ``" (did you mean 'x'?)"`` for the closest choice, or ``""`` when none is close."""
    match = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.5)
    return f" (did you mean '{match[0]}'?)" if match else ""
