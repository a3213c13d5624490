"""The error of a motion law that is not accepted, and the excerpt of a law shown in messages."""

from __future__ import annotations


class MotionLawError(ValueError):
    """A motion law that is not accepted.

    Attributes
    ----------
    message : str
        What is wrong and where, in words.
    column : int or None
        1-based column (character index + 1) in the law text of the offending construct, when
        known; a line break counts as one character.
    """

    def __init__(self, message: str, column: int | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.column = column

    def __str__(self) -> str:
        return self.message


def excerpt(text: str, limit: int = 60) -> str:
    """``repr`` of the text, shortened for messages to at most ``limit`` characters of text."""
    return repr(text if len(text) <= limit else text[: limit - 3] + "...")
