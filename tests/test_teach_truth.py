"""The ground truth of a taught approach pose is the true tool-in-part pose over the
same exposures the teach averaged, not the truth at the end of its window."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from conftest import installed

from dpc.spatial import invert

REPO = Path(__file__).resolve().parent.parent


def test_taught_approach_truth_is_taken_over_the_frames_averaged(tmp_path: Path) -> None:
    from dpc.job import Job
    from dpc.recipe.loader import load_recipe

    data = yaml.safe_load((REPO / "recipes" / "moving_cube_pose.yaml").read_text())
    data["part"] = str(REPO / "recipes" / data["part"])
    tracker = data["devices"]["tracker"]["config"]
    tracker["dynamics"] = "ideal"
    tracker["noise_scale"] = 0.0  # a perfect tracker: the taught pose is its truth
    tracker["dropout_prob"] = 0.0
    tracker["part_motion"] = {"drift_mm_s": [0.5, -0.3, 0.0], "drift_deg_s": 0.05}
    data["devices"]["robot"]["config"]["dynamics"] = "ideal"
    data["steps"] = [s for s in data["steps"] if "insert" not in s]
    data["steps"][-1]["teach_approach"]["samples"] = 20
    path = tmp_path / "teach.yaml"
    path.write_text(yaml.safe_dump(data))
    job = Job(load_recipe(path, [], manager=installed()), tmp_path / "out", installed(), seed=1)
    job.run()
    targets = job.context.targets
    assert len(targets) == 4
    tracker_dev = job.context.tracker
    truth_now = tracker_dev.true_poses()
    for target in targets.values():
        # noise-free frames: the taught pose is the truth over the same exposures, up to
        # the second-order term of averaging tool and part apart while the part turns and
        # shifts (≈ 2e-5 mm at these rates); the truth at the window's end is ≈ 0.1 mm off
        np.testing.assert_allclose(target.approach2part, target.true_approach2part, atol=1e-4)
    # the part moved meanwhile: the truth at the end of the job is far away
    last = list(targets.values())[-1]
    end = invert(truth_now["cube"]) @ truth_now["tool"]
    assert np.linalg.norm(end[:3, 3] - last.true_approach2part[:3, 3]) > 0.05
