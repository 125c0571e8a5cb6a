"""Registers the ``ctrack`` tracker (Creaform C-Track through the ``dpc-ctrack/1``
stream of a bridge, or a recording) and the commands ``dpc record``,
``dpc emulate ctrack`` and ``dpc noise``.

Declared in dpc's ``pyproject.toml`` as ``ctrack = "dpc_ctrack.plugin"`` under
``[project.entry-points.dpc]``, exactly as a third-party plugin would be. Importing
this module loads only the config schemas (pydantic); the client, the emulator,
the analysis and matplotlib are imported when used.
"""

from __future__ import annotations

from dpc.plugin import TrackerType, hookimpl

from .config import CTrackConfig


def _make_tracker(config: CTrackConfig, context):
    from .tracker import make_ctrack_tracker

    return make_ctrack_tracker(config, context)


@hookimpl
def dpc_trackers() -> list[TrackerType]:
    return [
        TrackerType(
            name="ctrack",
            factory=_make_tracker,
            config=CTrackConfig,
            description="Creaform C-Track via a dpc-ctrack/1 TCP bridge or a recording: 29 Hz, stale-data "
            "detection, per-model visibility, dynamic referencing, recording/replay, in-process emulator",
        )
    ]


@hookimpl
def dpc_cli_commands(subparsers) -> None:
    from .cli import add_commands

    add_commands(subparsers)
