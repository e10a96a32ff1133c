"""The one exception type that the CLI turns into a one-line message and exit status 2."""


class InputError(ValueError):
    """Bad user input: a file, a name, a shape or a value that cannot be used."""
