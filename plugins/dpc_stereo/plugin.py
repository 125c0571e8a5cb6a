"""Hook implementations of dpc_stereo: the ``stereo`` tracker and the ``dpc stereo``
commands. OpenCV is imported only when a tracker is built or a command runs."""

from __future__ import annotations

from dpc.plugin import TrackerType, hookimpl

from .tracker import StereoTrackerConfig


def _make_tracker(config: StereoTrackerConfig, context):
    from .tracker import make_stereo_tracker

    return make_stereo_tracker(config, context)


@hookimpl
def dpc_trackers() -> list[TrackerType]:
    return [
        TrackerType(
            name="stereo",
            factory=_make_tracker,
            config=StereoTrackerConfig,
            description="OpenCV stereo pair seeing retro-reflective targets (image files or two cameras)",
        )
    ]


@hookimpl
def dpc_cli_commands(subparsers) -> None:
    from .cli import add_commands

    add_commands(subparsers)
