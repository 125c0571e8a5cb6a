"""``dpc stereo …`` commands: calibrate, locate, triangulate, detect, info, render.

Exit codes: 0 success; 2 bad input (missing/unreadable file, wrong size, malformed
calibration or model); 3 the model was not found in the image pair.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

__all__ = ["add_commands"]


def add_commands(subparsers: Any) -> None:
    st = subparsers.add_parser(
        "stereo",
        help="OpenCV stereo tracker: calibrate a camera pair, locate target models in image pairs",
        description="Stereo tracker tools. Units: mm and degrees; 3-D output in the left camera frame.",
    )
    sub = st.add_subparsers(dest="stereo_command", metavar="COMMAND")
    st.set_defaults(handler=lambda args: (st.print_help(), 0)[1])

    cal = sub.add_parser(
        "calibrate", help="calibrate from ChArUco (or chessboard) image pairs → FileStorage YAML"
    )
    cal.add_argument(
        "--left",
        nargs="+",
        required=True,
        metavar="IMAGE",
        help="left images (or one glob / directory)",
    )
    cal.add_argument(
        "--right", nargs="+", required=True, metavar="IMAGE", help="right images, same order"
    )
    cal.add_argument(
        "--pattern",
        choices=("charuco", "chessboard"),
        default="charuco",
        help="calibration target: ChArUco board or plain chessboard",
    )
    cal.add_argument(
        "--squares",
        default="12x9",
        metavar="COLSxROWS",
        help="squares of the board, not inner corners (default 12x9)",
    )
    cal.add_argument(
        "--square-mm", type=float, default=40.0, help="square size (mm), sets the unit of T"
    )
    cal.add_argument("--marker-mm", type=float, default=30.0, help="ChArUco marker size (mm)")
    cal.add_argument(
        "--dictionary", default="DICT_5X5_100", help="ArUco dictionary (cv2.aruco name)"
    )
    cal.add_argument(
        "--dist-coeffs", type=int, choices=(4, 5, 8), default=5, help="distortion model (default 5)"
    )
    cal.add_argument("--out", type=Path, required=True, help="calibration file to write (YAML)")
    cal.add_argument("--json", action="store_true", help="print the result as JSON")
    cal.set_defaults(handler=_cmd_calibrate)

    loc = sub.add_parser("locate", help="pose of a target model in an image pair")
    loc.add_argument(
        "--calib", type=Path, required=True, help="stereo calibration file (YAML/JSON)"
    )
    loc.add_argument(
        "--model", type=Path, required=True, help="target model file (YAML; positions in mm)"
    )
    loc.add_argument(
        "images",
        type=Path,
        nargs="+",
        metavar="LEFT RIGHT",
        help="an image pair; several pairs (LEFT RIGHT LEFT RIGHT ...) are located in one process "
        "(imports and calibration paid once): with --json one JSON object per line",
    )
    loc.add_argument("--json", action="store_true", help="print the result as JSON")
    loc.set_defaults(handler=_cmd_locate)

    tri = sub.add_parser(
        "triangulate", help="3-D points (left camera frame, mm) of the targets in an image pair"
    )
    tri.add_argument(
        "--calib", type=Path, required=True, help="stereo calibration file (YAML/JSON)"
    )
    tri.add_argument("left", type=Path, help="left camera image")
    tri.add_argument("right", type=Path, help="right camera image")
    tri.add_argument("--json", action="store_true", help="print the points (mm) as JSON")
    tri.set_defaults(handler=_cmd_triangulate)

    det = sub.add_parser("detect", help="targets found (and blobs rejected) in one image")
    det.add_argument("image", type=Path, help="camera image (8- or 16-bit)")
    det.add_argument("--json", action="store_true", help="print the targets (px) as JSON")
    det.set_defaults(handler=_cmd_detect)

    inf = sub.add_parser("info", help="check a calibration file and summarise the rig")
    inf.add_argument(
        "--calib", type=Path, required=True, help="stereo calibration file (YAML/JSON)"
    )
    inf.add_argument("--json", action="store_true", help="print the summary as JSON")
    inf.set_defaults(handler=_cmd_info)

    ren = sub.add_parser(
        "render", help="render a test dataset from a known rig (images, truth, calibration)"
    )
    ren.add_argument("--out", type=Path, required=True, help="folder to write the image pairs to")
    ren.add_argument("--pairs", type=int, default=5, help="image pairs to render")
    ren.add_argument(
        "--calib-pairs", type=int, default=0, help="also render ChArUco calibration pairs"
    )
    ren.add_argument("--width", type=int, default=2448, help="image width (px)")
    ren.add_argument("--height", type=int, default=2048, help="image height (px)")
    ren.add_argument("--focal-mm", type=float, default=16.0, help="lens focal length (mm)")
    ren.add_argument("--pixel-um", type=float, default=3.45, help="pixel pitch (µm)")
    ren.add_argument(
        "--baseline-mm", type=float, default=600.0, help="distance between the cameras (mm)"
    )
    ren.add_argument(
        "--toe-in-deg", type=float, default=9.0, help="per camera; 0 for parallel cameras"
    )
    ren.add_argument("--k1", type=float, default=-0.08, help="radial distortion k1 of both cameras")
    ren.add_argument("--k2", type=float, default=0.12, help="radial distortion k2 of both cameras")
    ren.add_argument(
        "--distance-mm",
        type=float,
        nargs=2,
        default=(1300.0, 2200.0),
        metavar=("MIN", "MAX"),
        help="distance of the scene from the cameras, between MIN and MAX (mm)",
    )
    ren.add_argument("--tool-mm", type=float, default=6.0, help="tool target diameter (mm)")
    ren.add_argument("--cube-mm", type=float, default=9.0, help="cube target diameter (mm)")
    ren.add_argument("--noise", type=float, default=1.0, help="read noise σ (DN)")
    ren.add_argument("--blur", type=float, default=0.8, help="Gaussian blur σ (px)")
    ren.add_argument(
        "--spurious",
        type=int,
        nargs=2,
        default=(1, 3),
        metavar=("MIN", "MAX"),
        help="spurious bright blobs per image, between MIN and MAX",
    )
    ren.add_argument("--hide", type=int, default=1, help="targets hidden per pair")
    ren.add_argument("--seed", type=int, default=0, help="random seed ≥ 0 of the scene")
    ren.set_defaults(handler=_cmd_render)


# --------------------------------------------------------------------------- helpers


def _emit(data: dict[str, Any]) -> None:
    json.dump(data, sys.stdout, indent=None)
    sys.stdout.write("\n")


def _files(specs: list[str]) -> list[str]:
    import glob

    out: list[str] = []
    for s in specs:
        p = Path(s)
        if p.is_dir():
            out += sorted(
                str(f)
                for f in p.iterdir()
                if f.suffix.lower() in (".png", ".tif", ".tiff", ".bmp", ".jpg", ".pgm")
            )
        elif any(c in s for c in "*?["):
            out += sorted(glob.glob(s))
        else:
            out.append(s)
    return out


def _fmt_pose(T) -> str:
    from dpc.spatial import xyzwpr_from_pose

    x, y, z, w, p, r = xyzwpr_from_pose(T)
    return f"X {x:.4f}  Y {y:.4f}  Z {z:.4f}  W {w:.4f}  P {p:.4f}  R {r:.4f}"


# --------------------------------------------------------------------------- commands


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from .calibfile import save_calibration
    from .calibrate import calibrate_stereo
    from .errors import StereoInputError
    from .render import BoardSpec

    try:
        cols, rows = (int(v) for v in args.squares.lower().split("x"))
    except ValueError:
        raise StereoInputError(
            f"--squares {args.squares!r}: expected COLSxROWS, e.g. 12x9"
        ) from None
    if cols < 3 or rows < 3:
        raise StereoInputError(
            f"--squares {args.squares!r}: a board needs at least 3×3 squares",
            hint="count the squares of the printed board, not the inner corners, e.g. 12x9",
        )
    for opt, v in (("--square-mm", args.square_mm), ("--marker-mm", args.marker_mm)):
        if not math.isfinite(v) or v <= 0:
            raise StereoInputError(f"{opt} {v:g}: must be a positive size in mm")
    if args.pattern == "charuco" and args.marker_mm >= args.square_mm:
        raise StereoInputError(
            f"--marker-mm {args.marker_mm:g}: the ArUco marker must be smaller than the square "
            f"({args.square_mm:g} mm)"
        )
    if args.pattern == "charuco":
        import cv2

        if not hasattr(cv2.aruco, args.dictionary):
            raise StereoInputError(
                f"--dictionary {args.dictionary!r}: not an ArUco dictionary",
                hint="e.g. DICT_5X5_100",
            )
    board = BoardSpec(args.pattern, cols, rows, args.square_mm, args.marker_mm, args.dictionary)
    left, right = _files(args.left), _files(args.right)
    rep = calibrate_stereo(left, right, board, dist_coeffs=args.dist_coeffs)
    save_calibration(args.out, rep.calibration)
    if args.json:
        _emit({"calibration": str(args.out), **rep.as_json()})
    else:
        s = rep.calibration.summary()
        print(f"calibration written to {args.out} ({len(rep.pairs_used)} pairs)")
        print(
            f"  RMS reprojection error: left {rep.rms_left:.4f} px, right {rep.rms_right:.4f} px, stereo {rep.rms_stereo:.4f} px"
        )
        print(
            f"  focal lengths (px): left {s['focal_left_px'][0]:.2f} / {s['focal_left_px'][1]:.2f}, "
            f"right {s['focal_right_px'][0]:.2f} / {s['focal_right_px'][1]:.2f}"
        )
        print(
            f"  baseline {s['baseline_mm']:.3f} mm, optical axes converge by {s['convergence_deg']:.3f}°"
        )
        for k, why in rep.skipped.items():
            print(f"  skipped pair {k}: {why}")
    return 0


def _locator(calib: Path, models: list[Path]):
    from .calibfile import load_calibration
    from .model import load_model
    from .pipeline import StereoLocator

    cal = load_calibration(calib)
    return StereoLocator(cal, [load_model(m) for m in models], threads=1)


def _cmd_locate(args: argparse.Namespace) -> int:
    from dpc.errors import DpcError

    from .errors import StereoInputError
    from .model import load_model

    if len(args.images) % 2:
        raise StereoInputError(
            f"{len(args.images)} images given: locate takes pairs (LEFT RIGHT [LEFT RIGHT ...])"
        )
    model = load_model(args.model)
    loc = _locator(args.calib, [])
    loc.models = [model]
    pairs = list(zip(args.images[::2], args.images[1::2], strict=True))
    if len(pairs) == 1:
        return _locate_one(loc, model, *pairs[0], args.json, batch=False)
    codes = []
    for left, right in pairs:
        try:
            codes.append(_locate_one(loc, model, left, right, args.json, batch=True))
        except DpcError as exc:
            print(f"dpc: error: {exc.message}", file=sys.stderr)
            if exc.hint:
                print(f"  hint: {exc.hint}", file=sys.stderr)
            codes.append(exc.exit_code)
    # several pairs: 0 when every pair was located, else 2 if any input was unusable, else 3
    bad = [c for c in codes if c]
    return 0 if not bad else (2 if 2 in bad else max(bad))


def _locate_one(loc, model, left: Path, right: Path, as_json: bool, batch: bool) -> int:
    from .errors import ModelNotFound, StereoInputError

    try:
        result = loc.process_files(left, right)
    except StereoInputError:
        if as_json and batch:
            _emit({"left": str(left), "right": str(right), "pose": None, "error": "bad input"})
        raise
    if model.name not in result.poses:
        msg = result.failures.get(model.name, "not found")
        if as_json:
            out = {
                "pose": None,
                "targets": [None] * len(model),
                "residual_mm": None,
                "used": 0,
                "model": model.name,
                "error": msg,
            }
            if batch:
                out = {"left": str(left), "right": str(right), **out}
            _emit(out)
        raise ModelNotFound(f"{left}, {right}: {msg}")
    p = result.poses[model.name]
    if as_json:
        out = p.as_json()
        out["points_seen"] = len(result.points)
        out["timings_ms"] = {k: round(v, 2) for k, v in result.timings_ms.items()}
        if batch:
            out = {"left": str(left), "right": str(right), **out}
        _emit(out)
    else:
        if batch:
            print(f"{left}, {right}:")
        print(f"{model.name}: {_fmt_pose(p.pose)}   (mm, deg; model → left camera)")
        print(
            f"  {len(p.used)} of {len(model)} targets, residual {p.residual_mm:.4f} mm, "
            f"reprojection {p.reprojection_rms_px:.4f} px"
        )
        sp, sr = p.sigma_position_mm, p.sigma_rotation_deg
        print(
            f"  σ position {sp[0]:.4f} {sp[1]:.4f} {sp[2]:.4f} mm, σ rotation {sr[0]:.4f} {sr[1]:.4f} {sr[2]:.4f}°"
        )
        for d in p.dropped:
            print(f"  dropped {d}")
        if p.saturated:
            print(
                f"  {len(p.saturated)} target(s) with saturated cores (measured, flagged): "
                + ", ".join(str(i) for i in p.saturated)
            )
    return 0


def _cmd_triangulate(args: argparse.Namespace) -> int:
    loc = _locator(args.calib, [])
    result = loc.process_files(args.left, args.right)
    pts = result.points
    uniq = pts.unique
    points = [[round(float(c), 5) for c in x] for x in pts.X[uniq]]
    groups: dict[int, list[int]] = {}
    for k, g in enumerate(pts.group):
        if g >= 0:
            groups.setdefault(int(g), []).append(k)
    ambiguous = [
        {
            "candidates": [[round(float(c), 5) for c in pts.X[k]] for k in ks],
            "left_uv": [[round(float(c), 4) for c in result.blobs[0].uv[pts.left[k]]] for k in ks],
            "right_uv": [
                [round(float(c), 4) for c in result.blobs[1].uv[pts.right[k]]] for k in ks
            ],
        }
        for ks in groups.values()
    ]
    if args.json:
        _emit(
            {
                "points": points,
                "left_uv": [
                    [round(float(c), 4) for c in result.blobs[0].uv[i]] for i in pts.left[uniq]
                ],
                "right_uv": [
                    [round(float(c), 4) for c in result.blobs[1].uv[i]] for i in pts.right[uniq]
                ],
                "reprojection_px": [round(float(v), 5) for v in pts.reprojection_px[uniq]],
                "ambiguous": ambiguous,
                "unmatched": {"left": len(pts.unmatched[0]), "right": len(pts.unmatched[1])},
                "targets": {"left": len(result.blobs[0]), "right": len(result.blobs[1])},
            }
        )
    else:
        print(
            f"{len(points)} points (left camera frame, mm); {len(ambiguous)} ambiguous groups left out"
        )
        for p in points:
            print(f"  {p[0]:10.4f} {p[1]:10.4f} {p[2]:10.4f}")
    return 0


def _cmd_detect(args: argparse.Namespace) -> int:
    from .pipeline import load_image
    from .targets import detect_targets

    b = detect_targets(load_image(args.image))
    if args.json:
        _emit(
            {
                "targets": [
                    {
                        "uv": [round(float(u), 4), round(float(v), 4)],
                        "axes_px": [round(float(a), 2) for a in ax],
                        "area": int(ar),
                        "saturated_px": int(ns),
                    }
                    for (u, v), ax, ar, ns in zip(b.uv, b.axes, b.area, b.saturated, strict=True)
                ],
                "full_scale": b.full_scale,
                "local_background": b.local_background,
                "rejected": b.rejected,
                "threshold": b.threshold,
                "background": b.background,
                "noise": b.noise,
            }
        )
    else:
        print(
            f"{len(b)} targets (threshold {b.threshold:.1f}, background {b.background:.1f} ± {b.noise:.2f})"
        )
        for (u, v), ax, ns in zip(b.uv, b.axes, b.saturated, strict=True):
            flag = f"   saturated core ({ns} px)" if ns else ""
            print(f"  {u:9.3f} {v:9.3f}   {ax[0]:.1f} × {ax[1]:.1f} px{flag}")
        for r in b.rejected:
            print(f"  rejected at {r['uv'][0]:.0f},{r['uv'][1]:.0f}: {r['reason']}")
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    from .calibfile import load_calibration

    cal = load_calibration(args.calib)
    s = cal.summary()
    if args.json:
        _emit(s)
    else:
        w, h = cal.image_size
        print(
            f"{args.calib}: {w}×{h}, baseline {s['baseline_mm']:.3f} mm, convergence {s['convergence_deg']:.3f}°"
        )
        print(
            f"  left f {s['focal_left_px'][0]:.2f}/{s['focal_left_px'][1]:.2f} px, "
            f"right f {s['focal_right_px'][0]:.2f}/{s['focal_right_px'][1]:.2f} px"
        )
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    from .errors import StereoInputError

    _check_render_args(args)
    try:
        return _render(args)
    except OSError as exc:
        raise StereoInputError(
            f"--out {args.out}: cannot write the dataset there ({exc.strerror or exc})",
            hint="choose a writable folder",
        ) from None


def _check_render_args(args: argparse.Namespace) -> None:
    from .errors import StereoInputError

    positive = {
        "--width": args.width,
        "--height": args.height,
        "--focal-mm": args.focal_mm,
        "--pixel-um": args.pixel_um,
        "--baseline-mm": args.baseline_mm,
        "--tool-mm": args.tool_mm,
        "--cube-mm": args.cube_mm,
    }
    for opt, v in positive.items():
        if not math.isfinite(v) or v <= 0:
            raise StereoInputError(f"{opt} {v:g}: must be positive")
    if args.width < 64 or args.height < 64 or args.width * args.height > 50_000_000:
        raise StereoInputError(f"--width/--height {args.width}×{args.height}: 64 px to 50 MP")
    if not 0 <= args.pairs <= 10000 or not 0 <= args.calib_pairs <= 1000:
        raise StereoInputError("--pairs 0–10000 and --calib-pairs 0–1000")
    lo, hi = args.distance_mm
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
        raise StereoInputError(f"--distance-mm {lo:g} {hi:g}: expected 0 < MIN ≤ MAX")
    for opt, v in (("--noise", args.noise), ("--blur", args.blur)):
        if not math.isfinite(v) or v < 0:
            raise StereoInputError(f"{opt} {v:g}: must be ≥ 0")


def _render(args: argparse.Namespace) -> int:
    from .dataset import PairSpec, write_calibration_set, write_dataset
    from .render import BoardSpec, ImagingSpec, RigSpec

    rig = RigSpec(
        image_size=(args.width, args.height),
        focal_mm=args.focal_mm,
        pixel_um=args.pixel_um,
        baseline_mm=args.baseline_mm,
        toe_in_deg=args.toe_in_deg,
        distortion_left=(args.k1, args.k2, 1e-4, -2e-4, 0.0),
        distortion_right=(args.k1 * 0.95, args.k2 * 0.9, -1.5e-4, 1e-4, 0.0),
    )
    imaging = ImagingSpec(read_noise=args.noise, psf_sigma_px=args.blur)
    pairs = [
        PairSpec(tuple(args.distance_mm), tuple(args.spurious), args.hide)
        for _ in range(args.pairs)
    ]
    write_dataset(
        args.out,
        rig,
        pairs,
        imaging=imaging,
        seed=args.seed,
        tool_diameter=args.tool_mm,
        cube_diameter=args.cube_mm,
    )
    if args.calib_pairs:
        write_calibration_set(args.out, rig, BoardSpec(), args.calib_pairs, seed=args.seed)
    print(
        f"rendered {args.pairs} pairs"
        + (f" and {args.calib_pairs} calibration pairs" if args.calib_pairs else "")
        + f" into {args.out} (truth.json, calib_true.yml, models/)"
    )
    return 0
