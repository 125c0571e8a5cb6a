"""The answers of ``dpc history`` and of the page's ``/api/*``, from one store."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from dpc.records import AXES

from .spc import summary_stats
from .store import HistoryStore


def parse_date(text: str | None, what: str = "date") -> datetime | None:
    """``YYYY-MM-DD`` or an ISO time (UTC when no zone is given)."""
    if not text:
        return None
    try:
        t = datetime.fromisoformat(text)
    except ValueError:
        raise ValueError(f"{what} {text!r}: expected YYYY-MM-DD or an ISO time") from None
    return t if t.tzinfo else t.replace(tzinfo=UTC)


def series(
    store: HistoryStore, recipe: str | None, hole: str, truth: bool = False
) -> dict[str, Any]:
    """One hole's final error per axis over its recorded runs (oldest first), with the
    tolerance band: the input of the SPC chart."""
    rows = store.hole_rows(recipe=recipe, hole=hole)
    rows = [r for r in rows if r["kind"] == "hole"]
    prefix = "true_" if truth else "err_"
    return {
        "recipe": recipe,
        "hole": hole,
        "error": "true" if truth else "measured",
        "tol_mm": min((r["tol_mm"] for r in rows if r["tol_mm"] is not None), default=None),
        "tol_deg": min((r["tol_deg"] for r in rows if r["tol_deg"] is not None), default=None),
        "points": [
            {
                "run_id": r["run_id"],
                "recipe": r["recipe"],
                "started_at": r["started_at"],
                "round": r["round"],
                "status": r["status"],
                "reason": r["reason"],
                "error": {a: r[prefix + a] for a in AXES},
            }
            for r in rows
        ],
    }


def answer(store: HistoryStore, path: str, query: dict[str, str]) -> Any:
    """The JSON answer of ``/api/<path>`` (None: not found). Raises ValueError on a bad
    query value."""
    recipe = query.get("recipe") or None
    truth = query.get("truth") in ("1", "true", "yes")
    since, until = parse_date(query.get("since"), "since"), parse_date(query.get("until"), "until")
    if path == "/api/runs":
        limit = int(query.get("limit", "100"))
        return store.list_runs(
            recipe, query.get("status") or None, since, until, max(1, min(limit, 1000))
        )
    if path == "/api/run":
        return store.get_run(query["id"])
    if path == "/api/holes":
        return summary_stats(store.hole_summary(recipe, None, since, until, truth), truth)
    if path == "/api/series":
        return series(store, recipe, query["hole"], truth)
    return None
