"""Error classes that map to the exit codes of DESIGN.md.

``InputError`` (exit 2): bad input -- a file, mesh, key or selector. ``UnsolvableError`` (exit 3): a
problem that cannot be solved as posed (free rigid-body motion, infeasible stress limit). Any other
exception is a bug (exit 1). Messages are one line that names the file, key or selector and the way
out.
"""


class StressformError(Exception):
    """Base class of the errors the command line reports as one line."""

    exit_code = 1


class InputError(StressformError):
    """Bad input: file, mesh, key or selector (exit code 2)."""

    exit_code = 2


class UnsolvableError(StressformError):
    """A problem that cannot be solved as posed (exit code 3)."""

    exit_code = 3
