"""pytest fixtures for plugin tests. Load them with ``-p dpc.testing.pytest_plugin``
(e.g. ``addopts`` in ``[tool.pytest.ini_options]``, as ``dpc new-plugin`` writes it)
or ``pytest_plugins = ["dpc.testing.pytest_plugin"]`` in a top-level ``conftest.py``.

- ``dpc_context``: a fresh :class:`dpc.devices.DeviceContext` on a simulated clock
  (seed 0, no part) — :func:`dpc.testing.make_context`;
- ``dpc_real_context``: the same on a :class:`dpc.clock.RealClock`, for devices that
  run in real time (emulators over loopback, hardware);
- ``dpc_manager``: a plugin manager loaded from the installed ``dpc`` entry points
  (honours ``DPC_DISABLED_PLUGINS`` and ``DPC_PLUGIN_AUTOLOAD``), to check that a
  plugin is found and its records resolve as a job resolves them.
"""

from __future__ import annotations

from typing import Any

import pytest

from dpc.devices import DeviceContext


@pytest.fixture
def dpc_context() -> DeviceContext:
    """A fresh device context on a simulated clock (seed 0)."""
    from dpc.testing import make_context

    return make_context(seed=0)


@pytest.fixture
def dpc_real_context() -> DeviceContext:
    """A fresh device context on the real (monotonic) clock (seed 0)."""
    from dpc.clock import RealClock
    from dpc.testing import make_context

    return make_context(seed=0, clock=RealClock())


@pytest.fixture
def dpc_manager() -> Any:
    """A :class:`dpc.manager.PluginManager` with the installed plugins loaded."""
    from dpc.manager import PluginManager

    manager = PluginManager()
    manager.load_entrypoints()
    return manager
