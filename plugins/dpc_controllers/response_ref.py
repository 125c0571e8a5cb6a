"""The cell's response model a controller tunes itself from: its own ``response:``
(a preset name or a response file of ``dpc identify``), else the job's
(``DeviceContext.response``, from the recipe's ``estimator.response``), else the
``nominal`` preset."""

from __future__ import annotations

from typing import Any

from dpc.response import (
    ROBOT_PRESETS,
    TRACKER_PRESETS,
    RobotResponse,
    TrackerResponse,
    load_response_file,
)


def resolve_response(ref: str | None, context: Any) -> tuple[RobotResponse, TrackerResponse]:
    """(robot, tracker) response for a controller config's ``response`` value; a
    missing, malformed or foreign file is a :class:`dpc.errors.ConfigError`."""
    if ref is not None:
        if ref in ROBOT_PRESETS:
            return ROBOT_PRESETS[ref], TRACKER_PRESETS[ref]
        path = context.path(ref) if context is not None and hasattr(context, "path") else ref
        file = load_response_file(path)
        return file.robot, file.tracker or TRACKER_PRESETS["nominal"]
    cell = getattr(context, "response", None)
    if cell is not None:
        return cell
    return ROBOT_PRESETS["nominal"], TRACKER_PRESETS["nominal"]
