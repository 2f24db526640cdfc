"""Exceptions raised by boundtree. Messages say what was wrong and where."""


class Error(Exception):
    """Base class of every boundtree error."""


class InvalidMeshError(Error):
    """The mesh or file cannot be used (names the first bad triangle, value or line)."""


class BackendError(Error):
    """The requested backend or device is not available, or it failed."""


class MemoryLimitError(Error):
    """The memory bound is too small, or the device cannot give it. ``required_bytes`` is what
    the failing step needs: for a bound too small, a bound expected to work (the message says
    how it was found); for a pool the device could not reserve, the size asked; 0 if unknown."""

    def __init__(self, message, required_bytes=0):
        super().__init__(message)
        self.required_bytes = int(required_bytes)
