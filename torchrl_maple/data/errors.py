"""The one error type raised for bad offline data."""

from __future__ import annotations


class DatasetError(ValueError):
    """Bad offline data: the message names the file, the key, what is wrong and the fix."""

    def __init__(self, path: object, key: str | None, problem: str, fix: str | None = None):
        where = f"{path}" + (f" [{key}]" if key else "")
        message = f"{where}: {problem}"
        if fix:
            message += f". Fix: {fix}"
        super().__init__(message)
        self.path = path
        self.key = key
        self.problem = problem
