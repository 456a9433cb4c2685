"""ptrank's exceptions. Every one is a :class:`PtrankError`; the message is the CLI's one line."""

from __future__ import annotations

__all__ = ["PtrankError", "InvalidInputError", "FileError", "MissingFileError", "FitError"]


class PtrankError(Exception):
    """Base class of every error ptrank raises (alone: an internal error, please report it)."""


class InvalidInputError(PtrankError, ValueError):
    """Bad input: a wrong shape, dtype or value, an unknown setting, a corrupt file."""


class FileError(PtrankError, OSError):
    """The operating system refused a read or write (``filename`` names the path)."""

    def __str__(self) -> str:
        # The one-line message, not OSError's "[Errno …] …: filename" layout.
        return str(self.args[0]) if self.args else super().__str__()


class MissingFileError(FileError, FileNotFoundError):
    """A file or folder that does not exist."""


class FitError(PtrankError, RuntimeError):
    """A numerical failure: a fit that diverged, a matrix that is not positive definite."""
