"""The package's error hierarchy: every user mistake is a subclass of Rv12lError."""

from __future__ import annotations


class Rv12lError(Exception):
    """Base of every error this package raises for bad input.

    The command line turns any of these into a one-line message and exit status 2;
    anything else is a bug and keeps its traceback.
    """


class ModelError(Rv12lError):
    """A robot description that cannot be loaded or does not hold the asked-for chain."""


class InputError(Rv12lError, ValueError):
    """A joint vector, wrench or other numeric input of the wrong shape or not finite."""
