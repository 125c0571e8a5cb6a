"""Before the tests run: the project must be installed, or dpc cannot find the plugin."""

from __future__ import annotations

from importlib import metadata

import pytest


def pytest_configure(config: pytest.Config) -> None:
    """Stop at once, saying what to do, when ``__dist__`` is not installed: dpc finds
    plugins only through the ``dpc`` entry points of installed distributions."""
    try:
        metadata.distribution("__dist__")
    except metadata.PackageNotFoundError:
        raise pytest.UsageError(
            "__dist__ is not installed in this environment, so dpc cannot find the plugin "
            "__plugin__: run `pip install -e .` in this folder first (offline: `pip install "
            "--no-deps --no-build-isolation -e .`)"
        ) from None
