"""Errors a user can fix; the CLI prints them as one line, without a traceback."""


class UserError(ValueError):
    """Bad input: the message names the field, the value and the allowed range."""
