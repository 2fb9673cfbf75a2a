"""Errors for people: a bad input names its file and field."""

from __future__ import annotations


class InputError(ValueError):
    """Bad user input: ``file: field: reason``.

    >>> str(InputError("trace.csv", "tau", "row 3 is not a number"))
    'trace.csv: tau: row 3 is not a number'
    """

    def __init__(self, file: str, field: str, reason: str) -> None:
        self.file, self.field, self.reason = file, field, reason
        super().__init__(f"{file}: {field}: {reason}")
