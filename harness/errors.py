"""Errors that are the user's to fix.

The CLI turns a :class:`UserError` into one line on stderr and exit status 2;
every other exception is a bug and keeps its traceback.
"""


class UserError(Exception):
    """Bad input or environment: the message says what, where, and the fix."""


class InputValueError(UserError, ValueError):
    """A value the user gave is out of range or malformed."""


class InputTypeError(UserError, TypeError):
    """A value the user gave has the wrong type."""
