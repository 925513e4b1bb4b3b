"""The CLI's user-facing error."""


class CliError(Exception):
    """Printed as one line by ``testbed``; the process exits with ``code``."""

    def __init__(self, message: str, code: int = 1):
        super().__init__(message)
        self.code = code
