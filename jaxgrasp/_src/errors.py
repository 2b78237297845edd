"""The one exception users see for bad input."""


class InputError(ValueError):
    """Bad input from the user: a missing file, a mesh with no area, too few fingers, ...

    The message is one line that says what is wrong and what would be right.
    """


def one_line(err: BaseException) -> str:
    """A library's exception message as one short line, to quote inside an InputError."""
    text = " ".join(str(err).split()) or type(err).__name__
    return text[:200]
