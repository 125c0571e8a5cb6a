"""A process that records ``N`` runs of 4 holes each to one history through
:class:`dpc_history.recorder.Recorder` (the jobs' own path), for the tests that run
two at once: ``python history_writer.py TARGET FOLDER N``."""

from __future__ import annotations

import random
import sys
import uuid
from datetime import UTC, datetime
from pathlib import Path

from dpc_history.recorder import Recorder

AXES = ("x", "y", "z", "w", "p", "r")


def ops(run_uuid: str, k: int, holes: int = 4) -> list[dict]:
    now = datetime.now(UTC).isoformat()
    out = [
        {
            "op": "run",
            "run": {"uuid": run_uuid, "recipe": "two_writers", "started_at": now, "seed": k,
                    "tol_mm": 0.05, "tol_deg": 0.05},
        }
    ]  # fmt: skip
    for seq in range(holes):
        err = {a: round(random.gauss(0.002 * seq, 0.01), 6) for a in AXES}
        out.append(
            {
                "op": "hole",
                "run_uuid": run_uuid,
                "hole": {"seq": seq, "round": 1, "id": f"H{seq + 1}", "status": "inserted",
                         "reason": None, "time_to_tolerance_s": 1.0, "cycles": 3,
                         "final_error_measured": err, "final_error_true": err,
                         "overshoot_pct": dict.fromkeys(AXES, 0.0)},
            }
        )  # fmt: skip
    out.append({"op": "end", "run_uuid": run_uuid, "end": {"status": "completed", "exit_code": 0}})
    return out


def run_two_writers(target: str, folder: Path, n: int) -> None:
    """Two processes recording ``n`` runs each to ``target`` at once; both must succeed."""
    import subprocess

    procs = [
        subprocess.Popen(
            [sys.executable, __file__, target, str(folder / f"p{i}"), str(n)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err


def main(target: str, folder: Path, n: int) -> int:
    problems: list[str] = []
    for k in range(n):
        run_dir = folder / f"run{k}"
        run_dir.mkdir(parents=True, exist_ok=True)
        rec = Recorder(target, run_dir / "history.jsonl", lambda m, h: problems.append(m))
        for op in ops(str(uuid.uuid4()), k):
            rec.submit(op)
        if not rec.close():
            print("\n".join(problems), file=sys.stderr)
            return 1
    print(n)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], Path(sys.argv[2]), int(sys.argv[3])))
