"""The one exception type for bad input: the CLI prints its message and exits 2."""


class RseInputError(ValueError):
    """Bad input from a user: a file, a name or a value. The message is one line."""
