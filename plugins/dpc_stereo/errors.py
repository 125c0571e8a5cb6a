"""Errors of the stereo tracker, all :class:`dpc.errors.DpcError` so the CLI prints
them without a traceback (message naming the file and the problem, plus a hint)."""

from __future__ import annotations

from dpc.errors import DpcError


class StereoInputError(DpcError):
    """Bad input: a missing or unreadable image, a calibration or model file that is
    malformed, incomplete or in the wrong units. Nothing was measured."""

    exit_code = 2


class ModelNotFound(DpcError):
    """The model could not be located in the image pair (too few targets seen,
    an ambiguous fit, or a residual over the limit)."""

    exit_code = 3
