"""The one exception type for mistakes a user can fix.

Every stage raises :class:`R2R2RError` for bad input, missing files or a stage
run out of order. Its message is one line that says what is wrong and what to
do; the CLI prints it without a traceback. Any other exception is a bug.
"""

from __future__ import annotations


class R2R2RError(Exception):
    """A user-facing error: one line, what is wrong and what to do."""

    def __init__(self, message: str) -> None:
        line = " ".join(str(message).split())
        super().__init__(line)
        self.message = line

    def __str__(self) -> str:
        return self.message
