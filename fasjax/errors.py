"""The exceptions fasjax raises for a user's mistake, in one place.

Every mistake in what a user gives fasjax (a setting, a spec file, a results folder, an input
file) raises a :class:`FasjaxError`, a ``ValueError``, with one sentence that names what is
wrong and what is allowed. The command line prints these as one line and exits with status
2; any other exception is a bug and keeps its traceback (exit status 1). A mistake in the type
of a value is also a ``TypeError`` (:class:`SpecTypeError`, :class:`ConfigTypeError`), and a
missing input file also a ``FileNotFoundError`` (:class:`InputFileError`), so that code
written against the built-in exceptions keeps working.
"""

from __future__ import annotations


class FasjaxError(ValueError):
    """A mistake in what the user gave fasjax: reported in one line, never a traceback."""


class SpecError(FasjaxError):
    """A mistake in a spec file or in command-line settings (names the key and the range)."""


class SpecTypeError(SpecError, TypeError):
    """A spec value of the wrong type (a string where a number belongs, ...)."""


class ResultsFolderError(SpecError):
    """A results folder (``--out``) that cannot be used: another command's or another spec's
    results, a file where a folder belongs, a folder or a disk that cannot be written."""


class ConfigError(FasjaxError):
    """An invalid setting of the library: a :class:`fasjax.Config`, a simulation argument,
    a sampler's range, a controller's gains."""


class ConfigTypeError(ConfigError, TypeError):
    """A library setting of the wrong type, or an unknown setting name."""


class InputFileError(FasjaxError, FileNotFoundError):
    """An input file (spec, gains, results) that is missing, is a folder, or cannot be read."""


__all__ = ["ConfigError", "ConfigTypeError", "FasjaxError", "InputFileError",
           "ResultsFolderError", "SpecError", "SpecTypeError"]
