"""A throwaway test plugin that registers a tracker named ``sim``: the name the
built-in ``dpc_sim`` plugin already uses, so the plugin manager must refuse it."""

from dpc.plugin import TrackerType, hookimpl


def _make_tracker(config, context):  # never called: the clash is refused before
    raise AssertionError("the clashing 'sim' tracker must never be built")


@hookimpl
def dpc_trackers():
    return [TrackerType(name="sim", factory=_make_tracker, description="a second 'sim' (clash)")]
