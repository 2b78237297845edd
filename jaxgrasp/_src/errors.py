"""The one exception users see for bad input."""


class InputError(ValueError):
    """Bad input from the user: a missing file, a mesh with no area, too few fingers, ...

    The message is one line that says what is wrong and what would be right.
    """
