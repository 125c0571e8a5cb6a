"""Writing rendered datasets: a rig's true calibration, the model files, image
pairs of the tool and the cube with their ground truth, and calibration-board
image pairs with their true poses. ``samples/stereo/generate.py`` and
``dpc stereo render`` use it; the output is deterministic from the seed.

Layout of a dataset directory::

    calib_true.yml            the rig's exact calibration (FileStorage, T in mm)
    models/tool.yaml, models/cube.yaml
    pairs/NN_left.png, pairs/NN_right.png
    truth.json                per pair: poses, hidden targets, spurious blobs, true centres
    calib/left_NN.png, calib/right_NN.png, calib/truth.json   (when calibration pairs are asked for)
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .calibfile import save_calibration
from .render import BOARD_IMAGING, BoardSpec, ImagingSpec, RigSpec, render_board_pair
from .scenes import board_poses, random_scene, render_scene, seen_in_both

__all__ = ["PairSpec", "write_calibration_set", "write_dataset", "write_models"]


@dataclass
class PairSpec:
    """How one pair of a dataset varies from the dataset's defaults."""

    distance_mm: tuple[float, float] = (1300.0, 2200.0)
    spurious: tuple[int, int] = (1, 3)
    hide: int = 1
    imaging: dict[str, float] = field(default_factory=dict)
    """Overrides of :class:`ImagingSpec` fields (e.g. psf_sigma_px, read_noise)."""


def _png(path: Path, img: np.ndarray) -> None:
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    # run-length strategy: on noisy sensor images it is both the smallest and ~40× faster than level 9
    params = [
        cv2.IMWRITE_PNG_COMPRESSION,
        6,
        cv2.IMWRITE_PNG_STRATEGY,
        cv2.IMWRITE_PNG_STRATEGY_RLE,
    ]
    if not cv2.imwrite(str(path), img, params):
        raise OSError(f"cannot write {path}")


def write_models(
    out: Path, tool_diameter: float = 6.0, cube_diameter: float = 9.0
) -> dict[str, Path]:
    from .scenes import cube_model, tool_model

    paths = {}
    for m, note in (
        (tool_model(tool_diameter), "tool bracket; reported frame at the TCP (origin_offset)"),
        (cube_model(cube_diameter), "the thesis's 101.6 mm cube, frame at its centre"),
    ):
        p = out / "models" / f"{m.name}.yaml"
        p.parent.mkdir(parents=True, exist_ok=True)
        data = m.to_yaml_dict()
        data["description"] = note
        p.write_text(
            f"# {m.name}: {note} (rendered by dpc_stereo)\n"
            + yaml.safe_dump(data, sort_keys=False, default_flow_style=None)
        )
        paths[m.name] = p
    return paths


def write_dataset(
    out: Path | str,
    rig: RigSpec,
    pairs: list[PairSpec],
    *,
    imaging: ImagingSpec | None = None,
    seed: int = 0,
    tool_diameter: float = 6.0,
    cube_diameter: float = 9.0,
) -> dict[str, Any]:
    """Render ``pairs`` of the tool and the cube seen by ``rig``; returns the truth."""
    imaging = imaging or ImagingSpec()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    save_calibration(out / "calib_true.yml", rig.calibration())
    write_models(out, tool_diameter, cube_diameter)
    truth: dict[str, Any] = {"rig": _rig_dict(rig), "imaging": asdict(imaging), "pairs": []}
    for k, spec in enumerate(pairs):
        rng = np.random.default_rng([seed, k])
        scene = random_scene(
            rig,
            rng,
            spec.distance_mm,
            None,
            (tool_diameter, cube_diameter),
            spec.spurious,
            spec.hide,
        )
        im = replace(imaging, **spec.imaging)
        pair = render_scene(rig, scene, im, seed=int(rng.integers(2**31)))
        names = (f"pairs/{k:02d}_left.png", f"pairs/{k:02d}_right.png")
        _png(out / names[0], pair.left)
        _png(out / names[1], pair.right)
        entry = {
            "left": names[0],
            "right": names[1],
            "imaging": asdict(im),
            "seen_in_both": {m: seen_in_both(pair.truth, m) for m in scene.models},
            **pair.truth,
        }
        truth["pairs"].append(entry)
    (out / "truth.json").write_text(json.dumps(_rounded(truth), indent=1))
    return truth


def write_calibration_set(
    out: Path | str,
    rig: RigSpec,
    board: BoardSpec,
    n: int,
    *,
    seed: int = 0,
    imaging: ImagingSpec = BOARD_IMAGING,
    distance_mm: tuple[float, float] = (1400.0, 2400.0),
) -> tuple[list[Path], list[Path]]:
    """Render ``n`` board pairs at known poses into ``out/calib``."""
    out = Path(out) / "calib"
    rng = np.random.default_rng(seed)
    poses = board_poses(rig, board, n, rng, distance_mm=distance_mm)
    tex = board.texture(px_per_mm=max(2.0, 2.2 * rig.f_px / 1500.0))
    left, right = [], []
    for k, P in enumerate(poses):
        l_img, r_img = render_board_pair(
            rig, board, P, imaging, seed=int(rng.integers(2**31)), texture=tex
        )
        lp, rp = out / f"left_{k:02d}.png", out / f"right_{k:02d}.png"
        _png(lp, l_img)
        _png(rp, r_img)
        left.append(lp)
        right.append(rp)
    truth = {
        "board": asdict(board),
        "board2sensor": [P.tolist() for P in poses],
        "sensor2left": rig.sensor2left().tolist(),
        "imaging": asdict(imaging),
    }
    (out / "truth.json").write_text(json.dumps(_rounded(truth), indent=1))
    return left, right


def _rig_dict(rig: RigSpec) -> dict[str, Any]:
    d = asdict(rig)
    d["f_px"] = rig.f_px
    return d


def _rounded(x: Any) -> Any:
    """JSON-ready data; floats keep full precision (poses judge 0.001° errors)."""
    if isinstance(x, float):
        return x
    if isinstance(x, dict):
        return {k: _rounded(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_rounded(v) for v in x]
    if isinstance(x, np.floating):
        return float(x)
    if isinstance(x, np.integer):
        return int(x)
    return x
