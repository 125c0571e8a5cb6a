"""A throwaway test plugin whose hook name is misspelled (``dpc_trackerz`` for
``dpc_trackers``): the plugin manager must refuse it rather than ignore it."""

from dpc.plugin import TrackerType, hookimpl


def _make_tracker(config, context):  # never called
    raise AssertionError("a tracker of a refused plugin must never be built")


@hookimpl
def dpc_trackerz():
    return [TrackerType(name="typo_tracker", factory=_make_tracker, description="misspelled hook")]
