"""Errors of the open3d registrar."""

from __future__ import annotations

from dpc.errors import DpcError


class CloudError(DpcError):
    """The point cloud cannot be used: unreadable, empty, too few points, wrong units.
    Nothing was registered."""

    exit_code = 2


class RegistrationError(DpcError):
    """Registration failed or is ambiguous (the scan does not tell the symmetric poses
    of the part apart). ``details`` holds the figures that led to the refusal."""

    exit_code = 3

    def __init__(self, message: str, hint: str | None = None, details: dict | None = None) -> None:
        super().__init__(message, hint)
        self.details = details or {}
