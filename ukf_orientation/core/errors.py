"""The root of the package's exception classes.

Every area has one small exception class derived from :class:`UkfOrientationError`;
its message says what is wrong and what to fix, so a command-line front end can print it
as a single line instead of a traceback.
"""
from __future__ import annotations


class UkfOrientationError(Exception):
    """Base class of every error the package raises for a user's input."""
