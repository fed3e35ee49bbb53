"""The one error type for bad input: the CLI turns it into one line on stderr and exit
status 2. Its message names the file, line and field where it can."""


MAX_MESSAGE = 300  # characters: a field quoted from a bad file can be any length


class InputError(ValueError):
    """Bad input from the user: a file, a field, an argument. Never a bug of ours. Its
    message is always one line, however odd the text it quotes."""

    def __init__(self, message: str, source: str | None = None, line: int | None = None):
        where = source or ""
        if source and line is not None:
            where = f"{source}:{line}"
        text = f"{where}: {message}" if where else message
        text = text.replace("\r", "\\r").replace("\n", "\\n")
        if len(text) > MAX_MESSAGE:
            text = text[:MAX_MESSAGE - 3] + "..."
        super().__init__(text)
