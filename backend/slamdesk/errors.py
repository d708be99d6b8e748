"""Errors a user can act on. The CLI prints them as one line; the API returns them as 4xx."""


class SlamdeskError(Exception):
    """Base class of errors that carry a message meant for the user."""


class InputError(SlamdeskError):
    """Bad input: names the file, the line (or field) and what was expected."""

    def __init__(self, path, problem: str, line: int | None = None, field: str | None = None):
        self.path = str(path)
        self.line = line
        self.field = field
        self.problem = problem
        where = self.path
        if line is not None:
            where += f", line {line}"
        if field is not None:
            where += f", field {field}"
        super().__init__(f"{where}: {problem}")


class NotFound(SlamdeskError):
    pass


class Conflict(SlamdeskError):
    pass
