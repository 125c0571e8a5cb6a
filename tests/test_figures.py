"""The set-up and speed figures of the READMEs come from a measured run
(``benchmarks/bench_figures.py``, record ``benchmarks/figures.json``): every marked
block is exactly the rendering of the record, which names the machine it ran on."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    spec = importlib.util.spec_from_file_location(
        "bench_figures", ROOT / "benchmarks/bench_figures.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_readme_figures_are_the_rendering_of_the_measured_record() -> None:
    bench = _bench()
    record = json.loads((ROOT / "benchmarks/figures.json").read_text(encoding="utf-8"))
    assert "core" in record["machine"] and record["date"] and record["commit"]
    assert record["speed"]["no_plots"]["speed"] > 1 and record["setup"]["seconds"] > 0
    for rel, names in bench.TARGETS.items():
        found = bench.blocks((ROOT / rel).read_text(encoding="utf-8"))
        for name in names:
            assert found.get(name) == bench.render(name, record), (
                f"{rel}: block {name} is not the measured figure: run `bash scripts/figures.sh` "
                "(or bench_figures.py --render)"
            )
            assert record["machine"] in found[name] or name == "setup"


def test_render_names_machine_and_method() -> None:
    bench = _bench()
    rec = {
        "machine": "2-core Test CPU",
        "date": "2026-01-01",
        "commit": "abc",
        "setup": {"seconds": 90.0, "pip_cache": "warm", "load": "load average 1.0 / 1.0 / 1.0"},
        "speed": {
            "repeats": 3,
            "load": "load average 2.0 / 2.0 / 2.0",
            "with_plots": {"speed": 31.0, "command_s": 9.0, "sim_s": 73.0, "job_wall_s": 2.4},
            "no_plots": {
                "speed": 42.0,
                "command_s": 4.0,
                "speed_min": 41.0,
                "speed_max": 44.0,
                "sim_s": 73.0,
                "job_wall_s": 1.7,
            },
        },
    }
    assert "1.5 min on 2-core Test CPU" in bench.render("setup", rec)
    speed = bench.render("speed", rec)
    assert "runs 42× faster than real time (41–44×" in speed and "9.0 s drawing its five" in speed
    assert "2-core Test CPU" in bench.render("sim_speed", rec)
