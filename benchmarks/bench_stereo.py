#!/usr/bin/env python3
"""Accuracy and speed figures of the OpenCV stereo tracker (``plugins/dpc_stereo``),
run on demand, on pairs rendered on the fly at the issue's size.

The rig: two 2448×2048 cameras (3.45 µm pixels, 16 mm lenses, f ≈ 4638 px), 600 mm
apart, toed in 9° each, with lens distortion and a slightly misaligned right camera.
Each pair shows the tool (8 targets) and the thesis cube (18 targets) at 1.3–2.2 m,
target diameters drawn from 6–9 mm, one target hidden, 1–3 spurious blobs, blur σ
0.6–1.2 px, read noise 0.8–1.5 DN plus shot noise, 8-bit.

Figures:

1. target-centre error (px): detected centres against the projection of the true
   target centre (what triangulation needs), and against the centroid of the disc
   as drawn (the detector alone: a tilted disc's image centre is not the projection
   of its centre — the refinement models that when the model has normals);
2. model pose error at the reported frame's origin (the tool's TCP, the cube's
   centre), position (mm) and orientation (deg): median, 95th percentile, worst;
3. solved: every model with ≥ 4 targets measurably seen in both images must be found;
4. time per pair (detection + matching + pose of both models; wall and CPU, with
   the machine's load average, since the benchmark shares the machine);
5. calibration from a rendered ChArUco set: focal lengths (%) and baseline (mm)
   against the truth.

    .venv/bin/python benchmarks/bench_stereo.py                # 40 pairs + 16 calibration pairs (~3 min)
    .venv/bin/python benchmarks/bench_stereo.py --quick        # 8 pairs, 10 calibration pairs
    .venv/bin/python benchmarks/bench_stereo.py --pairs 100 --json stereo.json
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent

TARGET_CENTRE_RMS_PX = 0.02
TARGET_POS_MEDIAN_MM = 0.015
TARGET_POS_WORST_MM = 0.03
TARGET_ORI_MEDIAN_DEG = 0.02
TARGET_MS_PER_PAIR = 50.0
TARGET_FOCAL_PCT = 0.1
TARGET_BASELINE_MM = 0.05


def _render(args: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, dict, dict]:
    from dpc_stereo.render import ImagingSpec, RigSpec
    from dpc_stereo.scenes import random_scene, render_scene

    seed, k = args
    rig = RigSpec()
    rng = np.random.default_rng([seed, k])
    scene = random_scene(rig, rng, (1300.0, 2200.0), (6.0, 9.0), None, (1, 3), hide=1)
    imaging = ImagingSpec(
        psf_sigma_px=float(rng.uniform(0.6, 1.2)), read_noise=float(rng.uniform(0.8, 1.5))
    )
    pair = render_scene(rig, scene, imaging, seed=int(rng.integers(2**31)))
    models = {
        n: (m.points, m.diameter, m.normals, m.offset2targets) for n, m in scene.models.items()
    }
    return pair.left, pair.right, pair.truth, models


def _render_board(args: tuple[int, int, list]) -> tuple[np.ndarray, np.ndarray]:
    from dpc_stereo.render import BOARD_IMAGING, BoardSpec, RigSpec, render_board_pair

    seed, k, pose = args
    rig = RigSpec()
    board = BoardSpec()
    tex = board.texture(px_per_mm=max(2.0, 2.2 * rig.f_px / 1500.0))
    return render_board_pair(
        rig, board, np.array(pose), BOARD_IMAGING, seed=seed * 1000 + k, texture=tex
    )


def _pool(jobs: int):
    return mp.get_context("spawn").Pool(jobs) if jobs > 1 else None


def _map(pool, fn, items):
    return pool.map(fn, items) if pool is not None else [fn(i) for i in items]


def run_pairs(n: int, seed: int, jobs: int, threads: int) -> dict:
    from dpc_stereo.model import TargetModel
    from dpc_stereo.pipeline import StereoLocator
    from dpc_stereo.render import RigSpec
    from dpc_stereo.scenes import seen_in_both

    from dpc.spatial import invert, rotation_angle_deg

    t0 = time.perf_counter()
    pool = _pool(jobs)
    rendered = _map(pool, _render, [(seed, k) for k in range(n)])
    if pool is not None:
        pool.close()
        pool.join()
    render_s = time.perf_counter() - t0
    rig = RigSpec()
    cal = rig.calibration()
    centre_true, centre_drawn = [], []
    pos, ori, pos_centroid = (
        {"tool": [], "cube": []},
        {"tool": [], "cube": []},
        {"tool": [], "cube": []},
    )
    wall, cpu = [], []
    solved = attempted = 0
    failures: list[str] = []
    spurious_kinds: dict[str, int] = {}
    hidden = 0
    load0 = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    loc = StereoLocator(cal, [], threads=threads)
    # warm up (imports, first-call allocations)
    loc.models = [TargetModel(nm, *rendered[0][3][nm]) for nm in ("tool", "cube")]
    loc.process(rendered[0][0], rendered[0][1])
    for k, (left, right, truth, models) in enumerate(rendered):
        loc.models = [TargetModel(nm, *models[nm]) for nm in ("tool", "cube")]
        c0, w0 = time.process_time(), time.perf_counter()
        res = loc.process(left, right)
        wall.append(1e3 * (time.perf_counter() - w0))
        cpu.append(1e3 * (time.process_time() - c0))
        for s in truth["spurious"]:
            spurious_kinds[s["kind"]] = spurious_kinds.get(s["kind"], 0) + 1
        hidden += sum(len(v) for v in truth["hidden"].values())
        # centre errors: detected blobs against the targets drawn
        for cam in (0, 1):
            drawn = [t for t in truth["targets"] if t["uv"][cam] is not None]
            if not drawn or not len(res.blobs[cam]):
                continue
            tuv = np.array([t["uv"][cam] for t in drawn])
            buv = np.array([t["blob_uv"][cam] for t in drawn])
            d = np.linalg.norm(res.blobs[cam].uv[:, None] - tuv[None], axis=2)
            j = d.argmin(axis=1)
            ok = d[np.arange(len(j)), j] < 1.0
            centre_true.append(res.blobs[cam].uv[ok] - tuv[j[ok]])
            centre_drawn.append(res.blobs[cam].uv[ok] - buv[j[ok]])
        for name in ("tool", "cube"):
            seen = seen_in_both(truth, name)
            if len(seen) < 4:
                continue
            attempted += 1
            if name not in res.poses:
                failures.append(f"pair {k} {name}: {res.failures.get(name)} ({len(seen)} seen)")
                continue
            solved += 1
            p = res.poses[name]
            T = np.array(truth["poses"][name])
            E = invert(T) @ p.pose
            pos[name].append(float(np.linalg.norm(E[:3, 3])))
            ori[name].append(rotation_angle_deg(E[:3, :3]))
            T2 = np.array(truth["targets2left"][name])
            pts = models[name][0]
            c_true = T2[:3, :3] @ pts.mean(axis=0) + T2[:3, 3]
            c_est = p.targets2camera[:3, :3] @ pts.mean(axis=0) + p.targets2camera[:3, 3]
            pos_centroid[name].append(float(np.linalg.norm(c_est - c_true)))
    load1 = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    import cv2

    ct = np.vstack(centre_true)
    cd = np.vstack(centre_drawn)
    return {
        "pairs": n,
        "render_s": render_s,
        "centre_rms_px": float(np.sqrt(np.mean(np.sum(ct**2, axis=1)))),
        "centre_p95_px": float(np.percentile(np.linalg.norm(ct, axis=1), 95)),
        "centre_max_px": float(np.linalg.norm(ct, axis=1).max()),
        "centre_drawn_rms_px": float(np.sqrt(np.mean(np.sum(cd**2, axis=1)))),
        "centres": len(ct),
        "position_mm": pos,
        "orientation_deg": ori,
        "position_centroid_mm": pos_centroid,
        "solved": solved,
        "attempted": attempted,
        "failures": failures,
        "wall_ms": wall,
        "cpu_ms": cpu,
        "load": [load0, load1],
        "opencv_threads": cv2.getNumThreads(),
        "spurious": spurious_kinds,
        "hidden": hidden,
    }


def run_calibration(n: int, seed: int, jobs: int) -> dict:
    import cv2
    from dpc_stereo.calibrate import calibrate_stereo
    from dpc_stereo.render import BoardSpec, RigSpec
    from dpc_stereo.scenes import board_poses

    rig = RigSpec()
    board = BoardSpec()
    poses = board_poses(rig, board, n, np.random.default_rng(seed))
    t0 = time.perf_counter()
    pool = _pool(jobs)
    pairs = _map(pool, _render_board, [(seed, k, P.tolist()) for k, P in enumerate(poses)])
    if pool is not None:
        pool.close()
        pool.join()
    render_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory(prefix="bench-stereo-") as tmp:
        left, right = [], []
        for k, (l_img, r_img) in enumerate(pairs):
            lp, rp = Path(tmp) / f"left_{k:02d}.png", Path(tmp) / f"right_{k:02d}.png"
            cv2.imwrite(str(lp), l_img)
            cv2.imwrite(str(rp), r_img)
            left.append(lp)
            right.append(rp)
        t1 = time.perf_counter()
        rep = calibrate_stereo(left, right, board)
        calib_s = time.perf_counter() - t1
    cal, true = rep.calibration, rig.calibration()
    focal = {
        "left_fx": 100 * (cal.M1[0, 0] / true.M1[0, 0] - 1),
        "left_fy": 100 * (cal.M1[1, 1] / true.M1[1, 1] - 1),
        "right_fx": 100 * (cal.M2[0, 0] / true.M2[0, 0] - 1),
        "right_fy": 100 * (cal.M2[1, 1] / true.M2[1, 1] - 1),
    }
    return {
        "pairs": len(poses),
        "render_s": render_s,
        "calibrate_s": calib_s,
        "rms_left_px": rep.rms_left,
        "rms_right_px": rep.rms_right,
        "rms_stereo_px": rep.rms_stereo,
        "focal_error_pct": focal,
        "baseline_error_mm": cal.baseline_mm - true.baseline_mm,
        "principal_point_error_px": {
            "left": (cal.M1[:2, 2] - true.M1[:2, 2]).tolist(),
            "right": (cal.M2[:2, 2] - true.M2[:2, 2]).tolist(),
        },
        "T_error_mm": (cal.T - true.T).tolist(),
    }


def _stats(v) -> str:
    a = np.asarray(v, dtype=float)
    if a.size == 0:
        return "—"
    return f"median {np.median(a):.4f}  p95 {np.percentile(a, 95):.4f}  worst {a.max():.4f}  (n={a.size})"


def report(p: dict | None, c: dict | None) -> tuple[list[tuple[str, bool, str]], str]:
    lines = []
    checks: list[tuple[str, bool, str]] = []
    if p is not None:
        lines.append(
            f"pairs: {p['pairs']} rendered 2448×2048 in {p['render_s']:.0f} s; "
            f"{p['hidden']} targets hidden, spurious blobs {p['spurious']}"
        )
        lines.append(
            f"target centres ({p['centres']} detected): error vs the true centre's projection "
            f"RMS {p['centre_rms_px']:.4f} px, p95 {p['centre_p95_px']:.4f}, max {p['centre_max_px']:.4f}; "
            f"vs the drawn disc's centroid RMS {p['centre_drawn_rms_px']:.4f} px"
        )
        allp = p["position_mm"]["tool"] + p["position_mm"]["cube"]
        allo = p["orientation_deg"]["tool"] + p["orientation_deg"]["cube"]
        for name in ("tool", "cube"):
            lines.append(
                f"{name:5s} position error (mm, reported origin): {_stats(p['position_mm'][name])}"
            )
            lines.append(
                f"{name:5s} position error (mm, target centroid): {_stats(p['position_centroid_mm'][name])}"
            )
            lines.append(
                f"{name:5s} orientation error (deg):              {_stats(p['orientation_deg'][name])}"
            )
        lines.append(
            f"solved: {p['solved']} of {p['attempted']} models with ≥ 4 targets seen in both images"
        )
        for f in p["failures"]:
            lines.append(f"  not found: {f}")
        lines.append(f"time per pair (ms): wall {_stats(p['wall_ms'])}")
        lines.append(f"                    cpu  {_stats(p['cpu_ms'])}")
        lines.append(
            f"  (1-min load average {p['load'][0]:.1f} before / {p['load'][1]:.1f} after timing, "
            f"{os.cpu_count()} cores, OpenCV threads {p['opencv_threads']}: the machine is shared)"
        )
        checks += [
            (
                "target-centre error ≤ 0.02 px RMS",
                p["centre_rms_px"] <= TARGET_CENTRE_RMS_PX,
                f"{p['centre_rms_px']:.4f} px",
            ),
            (
                "model position error ≤ 0.015 mm median",
                float(np.median(allp)) <= TARGET_POS_MEDIAN_MM,
                f"{np.median(allp):.4f} mm",
            ),
            (
                "model position error ≤ 0.03 mm worst",
                float(np.max(allp)) <= TARGET_POS_WORST_MM,
                f"{np.max(allp):.4f} mm",
            ),
            (
                "orientation error ≤ 0.02° median",
                float(np.median(allo)) <= TARGET_ORI_MEDIAN_DEG,
                f"{np.median(allo):.4f}°",
            ),
            (
                "every model with ≥ 4 targets seen solved",
                p["solved"] == p["attempted"],
                f"{p['solved']}/{p['attempted']}",
            ),
            (
                "≤ 50 ms per pair (median wall)",
                float(np.median(p["wall_ms"])) <= TARGET_MS_PER_PAIR,
                f"{np.median(p['wall_ms']):.1f} ms (worst {np.max(p['wall_ms']):.1f})",
            ),
        ]
    if c is not None:
        f = c["focal_error_pct"]
        lines.append(
            f"calibration: {c['pairs']} ChArUco pairs (render {c['render_s']:.0f} s, calibrate {c['calibrate_s']:.1f} s); "
            f"RMS left {c['rms_left_px']:.4f}, right {c['rms_right_px']:.4f}, stereo {c['rms_stereo_px']:.4f} px"
        )
        lines.append(
            "  focal length errors (%): " + ", ".join(f"{k} {v:+.4f}" for k, v in f.items())
        )
        lines.append(
            f"  baseline error {c['baseline_error_mm']:+.4f} mm; T error {np.round(c['T_error_mm'], 4).tolist()} mm; "
            f"principal points {np.round(c['principal_point_error_px']['left'], 3).tolist()} / "
            f"{np.round(c['principal_point_error_px']['right'], 3).tolist()} px"
        )
        worst_f = max(abs(v) for v in f.values())
        checks += [
            (
                "calibration focal lengths within 0.1 %",
                worst_f <= TARGET_FOCAL_PCT,
                f"worst {worst_f:.4f} %",
            ),
            (
                "calibration baseline within 0.05 mm",
                abs(c["baseline_error_mm"]) <= TARGET_BASELINE_MM,
                f"{c['baseline_error_mm']:+.4f} mm",
            ),
        ]
    lines.append("targets:")
    for name, ok, value in checks:
        lines.append(f"  {'PASS' if ok else 'FAIL'}  {name}: {value}")
    return checks, "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=40)
    ap.add_argument("--calib-pairs", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--jobs", type=int, default=min(2, os.cpu_count() or 1), help="processes for rendering"
    )
    ap.add_argument(
        "--threads", type=int, default=1, choices=(1, 2), help="tracker detection threads"
    )
    ap.add_argument(
        "--opencv-threads",
        type=int,
        default=1,
        help="cv2.setNumThreads while timing (the tracker's default is 1)",
    )
    ap.add_argument("--quick", action="store_true", help="8 pairs and 10 calibration pairs")
    ap.add_argument("--no-calibration", action="store_true")
    ap.add_argument("--json", type=Path, default=None, help="write the figures as JSON")
    args = ap.parse_args(argv)
    if args.quick:
        args.pairs, args.calib_pairs = 8, 10
    if args.opencv_threads is not None:
        import cv2

        cv2.setNumThreads(args.opencv_threads)
    p = run_pairs(args.pairs, args.seed, args.jobs, args.threads) if args.pairs > 0 else None
    c = (
        None
        if args.no_calibration or args.calib_pairs <= 0
        else run_calibration(args.calib_pairs, args.seed, args.jobs)
    )
    checks, text = report(p, c)
    print(text)
    if args.json:
        args.json.write_text(
            json.dumps(
                {
                    "pairs": p,
                    "calibration": c,
                    "targets": [{"target": n, "pass": ok, "value": v} for n, ok, v in checks],
                },
                indent=1,
                default=float,
            )
        )
    return 0 if all(ok for _, ok, _ in checks) else 1


if __name__ == "__main__":
    sys.path.insert(0, str(REPO / "plugins"))
    sys.exit(main())
