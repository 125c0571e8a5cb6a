"""dpc's plugin conformance suite, for a plugin's own test suite.

Every check builds the device from its registered record (:class:`dpc.plugin.TrackerType`
etc.) the way a job does — config validated by its schema, then
``factory(config, context)`` — and checks the rules of ``docs/plugin-testing.md``:
schema well formed, Protocol satisfied, units (mm, deg) and frames sane, timing,
limits, determinism, errors of dpc's kinds, idempotent ``close()``. A broken rule
raises :class:`ConformanceError` (an ``AssertionError``: pytest shows it as a test
failure) naming the device and the rule; a passing check returns a
:class:`ConformanceReport` of what was checked and what was skipped (and why)::

    from dpc.testing import check_tracker_type, make_context
    from my_tracker.plugin import dpc_trackers

    def test_conformance():
        (record,) = dpc_trackers()
        report = check_tracker_type(record, config={"port": 5000}, context=make_context())
        assert not report.skipped, report

The pytest fixtures of :mod:`dpc.testing.pytest_plugin` (``dpc_context``,
``dpc_real_context``, ``dpc_manager``) load with ``-p dpc.testing.pytest_plugin``.
This package imports no plugin: it knows devices only through :mod:`dpc.devices`.
"""

from __future__ import annotations

from dpc.testing.conformance import *  # noqa: F403  (the public API, listed there)
from dpc.testing.conformance import __all__ as __all__
