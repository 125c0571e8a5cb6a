"""Errors of the stereo tracker, all :class:`dpc.errors.DpcError` so the CLI prints
them without a traceback (message naming the file and the problem, plus a hint)."""

from __future__ import annotations

from dpc.errors import ConfigError, DpcError


class StereoInputError(ConfigError):
    """Bad input: a missing or unreadable image, a calibration or model file that is
    malformed, incomplete or in the wrong units. Nothing was measured. A
    :class:`dpc.errors.ConfigError`, as the plugin rules ask of a factory."""

    exit_code = 2


class ModelNotFound(DpcError):
    """The model could not be located in the image pair (too few targets seen,
    an ambiguous fit, or a residual over the limit)."""

    exit_code = 3
