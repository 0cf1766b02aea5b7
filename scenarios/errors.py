"""The one error of bad scenario input, in a module of its own so that the schema, the
runners and the checkpoints all import it without importing each other."""

from __future__ import annotations

__all__ = ["ScenarioError"]


class ScenarioError(ValueError):
    """A scenario file (or a run's checkpoint, or a command-line option) is malformed;
    the message names the file, the key and the fix."""
