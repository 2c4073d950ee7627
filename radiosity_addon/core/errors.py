"""Errors the core raises for input it cannot bake; callers turn them into messages."""


class BakeInputError(ValueError):
    """The scene cannot be baked as given; the message names the cause for an artist."""


class BakeCancelled(Exception):
    """Raised inside a job when the caller cancelled; the job's partial result stays valid."""
