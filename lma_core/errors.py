"""The project's exceptions: each message names the file or field, what was expected and what was found."""

from __future__ import annotations

from pathlib import Path


class LmaError(Exception):
    """Base class of every error this project raises on purpose."""


class ConfigError(LmaError):
    """A preset or override is malformed: unknown key, wrong type, value out of range."""

    def __init__(self, source: str | Path, field: str, problem: str):
        self.source, self.field, self.problem = str(source), field, problem
        super().__init__(f"{source}: {field}: {problem}")


class InputFileError(LmaError):
    """A user file (motion clip, SMPL model, Rally, checkpoint) is missing, corrupt or hostile."""

    def __init__(self, path: str | Path, problem: str):
        self.path, self.problem = str(path), problem
        super().__init__(f"{path}: {problem}")


class UnsafePickleError(InputFileError):
    """A pickle asked to rebuild something other than arrays and plain containers."""


class SimulationError(LmaError):
    """The physics went unstable (NaN, MuJoCo warning) or was asked something impossible."""
