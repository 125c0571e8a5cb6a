"""Libraries a run imports before any device opens.

Some modules import a heavy library on first use, so that ``dpc --help`` and
``dpc validate`` stay quick (``scipy.linalg`` in :mod:`dpc.response_model`,
``scipy.special`` in :mod:`dpc.estimator`, ``scipy.optimize`` in :mod:`dpc.frames` and
:mod:`dpc.identify`, ``scipy.spatial.transform`` in the C-Track recordings). In a
run, that first use falls in the middle of a step, with the robot's link open: importing ``scipy.linalg`` took 0.44 s on a loaded 2-core
machine, and the thread that answers the controller (an in-process emulator, the
KUKA RSI reply thread) waited behind it — a Fanuc ``GET_STATUS`` went unanswered past
its 150 ms. :func:`import_run_libraries` imports them all before the devices are built
(:meth:`dpc.job.Job.build_devices` with ``connect``: ``dpc run``, ``dpc identify``).
"""

from __future__ import annotations

import importlib

RUN_LIBRARIES: tuple[str, ...] = (
    "scipy.linalg",
    "scipy.optimize",
    "scipy.spatial.transform",
    "scipy.special",
)
"""Imported by :func:`import_run_libraries`; a module that imports a library on first
use during a run adds it here (``tests/test_preload.py`` checks that a run imports
none after its devices open). Not ``scipy.stats``: its import alone takes 0.7–1.4 s
(its distributions' docstrings are built at import); the Student-t quantile comes from
``scipy.special``."""


def import_run_libraries() -> None:
    """Import :data:`RUN_LIBRARIES` (idempotent; ≈ 0.3–0.6 s the first time)."""
    for name in RUN_LIBRARIES:
        importlib.import_module(name)
