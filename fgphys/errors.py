"""The one error type for bad input: the CLI turns it into one line on stderr and exit
status 2. Its message names the file, line and field where it can."""


class InputError(ValueError):
    """Bad input from the user: a file, a field, an argument. Never a bug of ours."""

    def __init__(self, message: str, source: str | None = None, line: int | None = None):
        where = source or ""
        if source and line is not None:
            where = f"{source}:{line}"
        super().__init__(f"{where}: {message}" if where else message)
