"""Recording a run without touching its correction loop: the job's hooks hand
operations to :meth:`Recorder.submit` (a non-blocking put on a bounded queue) and a
background thread appends each to the run folder's journal (``history.jsonl``) and
writes it to the database.

When the database cannot be opened or written (unwritable path, server down, wrong
password, newer schema) the problem is said once, with what to do, the run goes on
and the journal keeps every record; at the end of the run the journal is written
once more (the server may be back), else ``dpc history import DIR`` writes it later.
"""

from __future__ import annotations

import json
import queue
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from dpc.errors import DpcError

from .entries import read_journal
from .store import HistoryStore, HistoryUnavailable

_STOP = object()


class Recorder:
    """Writes the operations of one run to ``journal`` and the database ``target``.

    ``say(message, hint)`` is called (from the writer thread) at most once per kind of
    problem. ``queue_size`` bounds what waits for the thread; a full queue never
    blocks: the operation goes to the journal at once and the database gets it at
    the end of the run.
    """

    def __init__(
        self,
        target: str,
        journal: Path,
        say: Callable[[str, str | None], None],
        queue_size: int = 256,
        connect_timeout_s: float = 5.0,
    ) -> None:
        self.target = target
        self.journal = Path(journal)
        self.say = say
        self.connect_timeout_s = connect_timeout_s
        self.problems: list[str] = []
        """What went wrong, in order (each said once)."""
        self.written = 0
        """Operations written to the database."""
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=queue_size)
        self._lock = threading.Lock()  # the journal file
        self._store: HistoryStore | None = None
        self._db_failed = False
        self._behind = False  # some operation is only in the journal
        self._said: set[str] = set()
        self._done = threading.Event()  # everything written (the engine may still close)
        self._thread = threading.Thread(target=self._work, name="dpc-history", daemon=True)
        self._thread.start()

    # -- the job's side (never blocks) ----------------------------------------------------

    def submit(self, op: dict[str, Any]) -> None:
        try:
            self._queue.put_nowait(op)
        except queue.Full:
            self._behind = True
            self._append(op)

    def close(self, timeout_s: float = 15.0) -> bool:
        """Write what is queued (then the journal, if the database missed some of it);
        True when everything reached the database. The thread closes the database
        after this returns."""
        try:
            self._queue.put(_STOP, timeout=timeout_s)
        except queue.Full:
            pass
        if not self._done.wait(timeout_s):
            self._problem(
                "slow",
                f"history: still writing to {self._where()} after {timeout_s:g} s; the run's "
                f"records are in {self.journal}",
                f"write them later with `dpc history import {self.journal.parent}`",
            )
            return False
        return not self._db_failed and not self._behind

    # -- the writer thread ---------------------------------------------------------------

    def _where(self) -> str:
        from .store import shown

        return shown(self.target)

    def _problem(self, kind: str, message: str, hint: str | None) -> None:
        if kind in self._said:
            return
        self._said.add(kind)
        self.problems.append(message)
        try:
            self.say(message, hint)
        except Exception:  # saying must not stop the recording
            pass

    def _db_problem(self, exc: BaseException) -> None:
        self._db_failed = True
        if isinstance(exc, DpcError):
            message, hint = exc.message, exc.hint
        else:
            message, hint = f"history {self._where()}: {type(exc).__name__}: {exc}", None
        where = self.journal.parent
        self._problem(
            "db",
            f"{message} — this run goes on; its history is kept in {self.journal}",
            f"{hint + '; then ' if hint else ''}`dpc history import {where}` writes it",
        )

    def _append(self, op: dict[str, Any]) -> None:
        line = json.dumps(op, allow_nan=False, ensure_ascii=False)
        try:
            with self._lock, open(self.journal, "a", encoding="utf-8") as f:
                f.write(line + "\n")
        except OSError as exc:
            self._problem(
                "journal",
                f"history: cannot write {self.journal}: {exc.strerror or exc}",
                "the database still gets the records while it can",
            )

    def _open(self) -> HistoryStore | None:
        if self._store is None and not self._db_failed:
            try:
                self._store = HistoryStore(self.target, connect_timeout_s=self.connect_timeout_s)
            except Exception as exc:
                self._db_problem(exc)
        return self._store

    def _work(self) -> None:
        stop = False
        while not stop:
            batch = [self._queue.get()]
            while True:  # what queued meanwhile goes in the same transaction
                try:
                    batch.append(self._queue.get_nowait())
                except queue.Empty:
                    break
            if _STOP in batch:
                stop = True
                batch = [op for op in batch if op is not _STOP]
            if not batch:
                continue
            for op in batch:
                self._append(op)
            store = self._open()
            if store is None:
                continue
            try:
                store.apply_all(batch)
                self.written += len(batch)
            except Exception as exc:
                self._db_problem(store.unavailable(exc) if not isinstance(exc, DpcError) else exc)
        if self._db_failed or self._behind:
            self._catch_up()
        self._done.set()
        if self._store is not None:  # SQLite checkpoints its WAL here: nobody waits for it
            self._store.close()

    def _catch_up(self) -> None:
        """The end of the run: write the whole journal once more (idempotent)."""
        if self._store is not None:
            self._store.close()
        self._store, failed = None, self._db_failed
        self._db_failed = False
        store = self._open()
        if store is None:
            self._db_failed = True
            return
        try:
            store.apply_all(read_journal(self.journal))
        except Exception:
            self._db_failed = True
            return
        self._behind = False
        if failed:
            self.problems.append(f"history: written to {self._where()} at the end of the run")
            try:
                self.say(self.problems[-1], None)
            except Exception:
                pass

    def __repr__(self) -> str:  # pragma: no cover - debugging aid
        return f"Recorder({self._where()!r}, journal={self.journal})"


__all__ = ["HistoryUnavailable", "Recorder"]
