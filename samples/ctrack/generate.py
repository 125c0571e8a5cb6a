#!/usr/bin/env python3
"""Generate the sample static C-Track recording ``static_tool_1000.jsonl``.

A synthetic stand-in for the thesis's static measurement (§3.4, Fig. 3.12): the
robot holds the tool still in front of the C-Track for ~34 s (1000 frames at 29 Hz)
while the tracker also sees the cube and a dynamic-reference model. Each pose gets
the emulator's C-Track measurement model (:class:`dpc_ctrack.noise_model.CTrackNoise`):
Gaussian noise along the sensor X/Y/Z with σ = p-p / 6.5 of the thesis's
0.06 / 0.05 / 0.12 mm (the range of 1000 Gaussian samples is ≈ 6.5 σ), 0.003° of
rotation noise, a few short occlusions, the number of targets and a residual, and
a little timing jitter. Deterministic: the same seed gives the same bytes.

    .venv/bin/python samples/ctrack/generate.py            # rewrites the sample next to this file
    .venv/bin/python samples/ctrack/generate.py --out /tmp/x.jsonl --frames 2000 --seed 3
    .venv/bin/dpc noise samples/ctrack/static_tool_1000.jsonl --model tool
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE / "static_tool_1000.jsonl"
SEED = 2016


def generate(out: Path, frames: int = 1000, seed: int = SEED, rate_hz: float = 29.0) -> Path:
    from dpc_ctrack.noise_model import CTrackNoise
    from dpc_ctrack.protocol import Frame, ModelSample
    from dpc_ctrack.recording import RecordingWriter
    from dpc_sim.world import default_sensor2world

    from dpc.spatial import invert, make_transform, pose_from_xyzwpr

    rng = np.random.default_rng(seed)
    noise = CTrackNoise(
        rng, dropout_prob=0.002, dropout_frames=3, targets={"tool": 8, "cube": 18, "ref": 6}
    )
    world2sensor = invert(default_sensor2world())
    cube2world = make_transform(translation_mm=(1100.0, 0.0, -250.0))
    # the robot holds the tool still beside the cube, pointing down (as in Fig. 3.12)
    tool2world = pose_from_xyzwpr((1050.0, -180.0, -120.0, 180.0, 0.0, 0.0))
    ref2world = pose_from_xyzwpr((1000.0, 300.0, -400.0, 0.0, 0.0, 0.0))
    truth = {
        "tool": world2sensor @ tool2world,
        "cube": world2sensor @ cube2world,
        "ref": world2sensor @ ref2world,
    }
    t0 = 1000.0  # the bridge's clock does not start at zero
    with RecordingWriter(
        out,
        rate_hz=rate_hz,
        models=list(truth),
        source=f"samples/ctrack/generate.py --seed {seed} (synthetic, thesis §3.4 noise)",
        extra={
            "created": "generated",
            "note": "static tool, cube and reference; σ = 0.0092/0.0077/0.0185 mm",
        },
    ) as writer:
        for k in range(frames):
            t = t0 + k / rate_hz + float(rng.normal(0.0, 0.0005))
            samples = []
            for name, T in truth.items():
                seen = noise.visible(name)
                samples.append(
                    ModelSample(
                        name,
                        seen,
                        noise.perturb(T) if seen else None,
                        noise.targets_seen(name, seen),
                        round(noise.residual(), 6) if seen else None,
                    )
                )
            writer.write(Frame(t, {s.name: s for s in samples}, seq=k))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=DEFAULT_OUT)
    p.add_argument("--frames", type=int, default=1000)
    p.add_argument("--seed", type=int, default=SEED)
    args = p.parse_args(argv)
    print(f"wrote {generate(args.out, args.frames, args.seed)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
