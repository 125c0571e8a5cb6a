"""Error types of dpc. Every error a user can cause is a :class:`DpcError` with a
message that says where and why, and an optional hint. The CLI prints them without
a traceback and exits with :attr:`DpcError.exit_code`."""

from __future__ import annotations


class DpcError(Exception):
    """Base of every error dpc reports to a user."""

    exit_code = 1

    def __init__(self, message: str, hint: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.hint = hint

    def __str__(self) -> str:
        return self.message if not self.hint else f"{self.message}\n  hint: {self.hint}"

    def add_context(self, where: str) -> DpcError:
        """Prefix ``where`` (``steps[3] insert``, ``round 1 hole H2``) to the message, in
        place: the error keeps its type, exit code and attributes (an alarm's ``code``);
        ``context`` lists what was added, outermost last. Returns the error itself."""
        message = getattr(self, "message", None) or (str(self.args[0]) if self.args else "")
        self.context: list[str] = [*getattr(self, "context", []), where]
        self.message = f"{where}: {message}"
        if not hasattr(self, "hint"):
            self.hint = None
        return self


class RecipeError(DpcError):
    """A recipe (or a file it names) is malformed or invalid. Nothing has run."""

    exit_code = 2


class ConfigError(DpcError):
    """A plugin's configuration is invalid (raised by factories and config schemas)."""

    exit_code = 2


class PluginError(DpcError):
    """A plugin could not be loaded, is misdeclared, or clashes with another."""

    exit_code = 2


class UsageError(DpcError):
    """A command-line argument or an output location cannot be used (a file where a
    folder is needed, an unwritable folder, a port out of range). Nothing has run."""

    exit_code = 2


class PluginHookError(DpcError):
    """A plugin's lifecycle hook raised an unexpected exception (a bug in that plugin);
    the step it was called for is aborted and the job stops."""

    exit_code = 1


class TeachError(DpcError):
    """Teaching or probing could not give a frame, a TCP or a target from what was
    measured (degenerate points, a poor fit): exit 3, like a part that could not be
    located."""

    exit_code = 3


class DeviceError(DpcError):
    """A device failed at run time (link lost, alarm, timeout)."""

    exit_code = 4


class TrackingLost(DeviceError):
    """The tracker gave no usable frame within the allowed time."""


class AbortError(DpcError):
    """The correction of a hole was aborted by a safety rule; ``reason`` is for the report."""

    exit_code = 5

    def __init__(self, reason: str, hint: str | None = None) -> None:
        super().__init__(reason, hint)
        self.reason = reason
