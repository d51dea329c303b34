"""The one error type the stages raise for what a user must fix or know (a one-line message)."""

from __future__ import annotations


class StageError(Exception):
    """A one-line error of a stage (record, train, eval, DAgger, PPO, ...).

    ``exit_code`` is what the console script exits with: 2 for a bad request (nothing was written), 1 for
    a run that failed midway (what finished is kept).
    """

    def __init__(self, message: str, exit_code: int = 2) -> None:
        super().__init__(message)
        self.exit_code = exit_code
