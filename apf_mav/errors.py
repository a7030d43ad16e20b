"""Errors meant for people: one line naming the field and the value."""

from __future__ import annotations


class InputError(ValueError):
    """A user's file, argument or value is wrong.

    The message is one line that names the field and the offending value; the
    command line prints it and exits with status 2, never a traceback.
    """

    def __init__(self, where: str, message: str) -> None:
        super().__init__(f"{where}: {message}")
        self.where = where


class LinkFailure(Exception):
    """The vehicle or its link failed before the flight could start (it did not start, answer or take off).

    One line; the command line prints it and exits with status 3 (as ``apf-mav fly`` does for a link
    that fails before flight).
    """
