"""The project's exceptions.

Every error names the file (and where known the line, frame or key) and what is
wrong, so that the CLI can print it as one line (CONVENTIONS.md §11). Library
code raises these; only the CLI turns them into exit codes.
"""

from __future__ import annotations


class FarmmapError(Exception):
    """Base of every error this project raises on purpose."""

    exit_code: int = 1


class InputError(FarmmapError):
    """Bad input: a survey, a config or a CLI argument. Exit code 2."""

    exit_code = 2


class ConfigError(InputError):
    """A config file has an unknown key, a wrong type or a bad value."""


class SurveyError(InputError):
    """A survey folder breaks SURVEY_FORMAT.md (raised by readers on first problem)."""


class GeodesyError(FarmmapError):
    """Coordinates outside what the geodesy can handle (e.g. a pole, a bad EPSG)."""
