"""User-facing errors: the CLI prints these as one clear message, without a traceback."""

from __future__ import annotations


class GFCError(Exception):
    """A problem with the user's input (a file, a spec, a checkpoint) or an unusable result."""


class SpecError(GFCError):
    """A malformed graph file, task spec or factor signature.

    The message names the file, the entry and the problem.
    """

    def __init__(self, problem: str, *, file: str | None = None, entry: str | None = None,
                 line: int | None = None) -> None:
        self.problem, self.file, self.entry, self.line = problem, file, entry, line
        where = []
        if file:
            where.append(f"{file}:{line}" if line is not None else file)
        if entry:
            where.append(entry)
        super().__init__(f"{': '.join(where)}: {problem}" if where else problem)


class CheckpointError(GFCError):
    """A checkpoint that is missing, corrupt, or does not match what it is used for."""


class SamplingError(GFCError):
    """Sampling produced an unusable result (NaN or inf)."""
