"""The example third-party plugin ``examples/dpc-udp-tracker``, installed the way its
author would install it — its own distribution, ``pip install -e`` into a throw-away
environment, found through the ``dpc`` entry-point group — and used by its recipe:
``dpc plugins`` lists it, ``dpc run`` inserts holes with it (the tracker reading DTrack
datagrams of the simulated cell over loopback UDP, real time), and the example's own
test suite passes in that environment."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from plugin_venv import make_plugin_venv, plugin_env, run_in_plugin_env, venv_python

pytestmark = pytest.mark.realtime  # its loopback tests are wall-clock: the serial pass

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "dpc-udp-tracker"
RECIPE = EXAMPLE / "recipes" / "moving_cube_udp.yaml"


@pytest.fixture(scope="module")
def venv_bin(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_plugin_venv(tmp_path_factory.mktemp("udp-tracker"), EXAMPLE)


def run(cmd: list[str | Path], timeout_s: float, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    assert "DPC_PLUGIN_AUTOLOAD" not in plugin_env()  # third-party plugins load
    return run_in_plugin_env(cmd, timeout_s, cwd)


def test_dpc_plugins_lists_the_installed_example(venv_bin: Path) -> None:
    proc = run([venv_bin / "dpc", "plugins"], 60)
    assert proc.returncode == 0, proc.stderr
    line = next(ln for ln in proc.stdout.splitlines() if "udp_tracker" in ln)
    assert line.split()[:2] == ["tracker", "udp_tracker"]
    assert "(dpc-udp-tracker 0.1.0, module dpc_udp_tracker.plugin)" in line
    assert "dpc udp-send" in proc.stdout


@pytest.mark.slow
def test_recipe_inserts_holes_with_the_udp_tracker(venv_bin: Path, tmp_path: Path) -> None:
    """moving_cube_udp, shortened to two holes and quicker teaching (≈ 12 s real time)."""
    out = tmp_path / "run"
    overrides = [
        "steps.0.teach_uframe.samples=10",
        "steps.1.teach_approach.holes=[H1,H2]",
        "steps.1.teach_approach.samples=20",
        "steps.2.insert.holes=[H1,H2]",
        "devices.robot.config.jog_s=1.0",
    ]
    cmd: list[str | Path] = [venv_bin / "dpc", "run", "--no-plots", RECIPE, "--out", out]
    for o in overrides:
        cmd += ["--set", o]
    proc = run(cmd, 180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "completed" and report["meta"]["tracker"] == "udp_tracker"
    holes = report["rounds"][0]["holes"]
    assert [h["id"] for h in holes] == ["H1", "H2"]
    for h in holes:
        assert h["status"] == "inserted", h
        assert h["insertion"]["clear"], h  # judged on the cell's ground truth
        assert all(abs(v) <= 0.05 for v in h["final_error_measured"].values()), h
        assert all(abs(v) <= 0.1 for v in h["final_error_true"].values()), h
    assert "holes inserted 2/2" in proc.stdout


@pytest.mark.slow
@pytest.mark.realtime  # the example's own tests include wall-clock ones (a 60 Hz sender seen
# through a blocking move, a sender that stops): in the serial pass, not beside 2 workers
def test_the_examples_own_tests_pass_in_its_environment(venv_bin: Path) -> None:
    proc = run(
        [venv_python(venv_bin), "-m", "pytest", "-q", "-p", "no:cacheprovider"], 300, EXAMPLE
    )
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
    assert " passed" in proc.stdout and "failed" not in proc.stdout
