"""The ART DTrack ASCII output over UDP: parse and encode datagrams.

DTrack (the software of ART's optical trackers) sends one UDP datagram per tracking
frame (every n-th with its output *divisor*) to the hosts and ports of its output
settings. A datagram is ASCII text, one line per kind of data, each line starting
with an identifier::

    fr 21753
    ts 39596.024831
    6dcal 2
    6d 1 [0 1.000][326.848 -187.216 109.503 -160.4704 -3.6963 -7.0913][-0.940508 -0.339238 ...]

The lines a pose tracker needs, as the ART user manual (appendix "Output of
measurement data via Ethernet") defines them:

=========  ====================================================================
``fr N``   frame counter (unsigned integer)
``ts T``   timestamp: seconds since 00:00 UTC of the day, with microseconds
``6dcal N``  number of calibrated bodies (all 6-DoF targets)
``6d N``   standard 6-DoF bodies: ``N`` = number of *tracked* bodies, then per body
           three blocks ``[id qu][sx sy sz η θ φ][b0 b1 b2 b3 b4 b5 b6 b7 b8]``:
           the body id (starting with 0) and a quality value; the position (mm)
           and three angles (deg); the rotation matrix, **column-wise**::

               R = | b0 b3 b6 |
                   | b1 b4 b7 |
                   | b2 b5 b8 |

           A body that is not tracked does not appear. ART recommends the matrix
           over the angles (``R = Rx(φ)·Ry(θ)·Rz(η)``); dpc uses only the matrix.
=========  ====================================================================

``R`` and ``s`` give the body's pose in the room (sensor) frame: ``p_room = R·p_body
+ s``, i.e. :meth:`Body.pose` is ``body2sensor`` (mm). Lines are separated by CR
and/or LF; other identifiers (``3d``, ``6df2``, ``6dmt2``, ``gl``, …) are ignored,
as ART's own client code does, so the parser accepts any output selection.

Checked against the manual's example line (column-wise matrix, angle convention:
``tests/test_dtrack.py``) and against the DTrack client that ART maintains in VRPN
(``vrpn_Tracker_DTrack.C``: the line identifiers, ``[...]`` blocks, mm, the
day-relative ``ts``, the column order of the matrix).

Validation: a datagram that does not follow this grammar is refused whole
(:class:`MalformedDatagram`, with the line and the reason); a body whose numbers are
well-formed but not a pose (NaN or infinity, a matrix that is not a rotation, a
position beyond ``max_range_mm``, an id given twice) is kept with a
:attr:`Body.problem` and no pose.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

KNOWN = ("fr", "ts", "6dcal", "6d")
"""The line identifiers this module interprets."""

_IDENT = re.compile(r"[0-9a-z]+\Z")
_LINES = re.compile(r"[\r\n]+")
_BLOCK = re.compile(r"\[([^\[\]]*)\]")


class MalformedDatagram(ValueError):
    """A datagram that is not DTrack ASCII output; ``reason`` says where and why."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass(frozen=True)
class Limits:
    """What a body's pose must satisfy to be used."""

    max_range_mm: float = 20000.0
    """largest |x|, |y|, |z| of a position (mm); farther is a wrong pose"""
    orthonormal_tol: float = 1e-3
    """largest |RᵀR − I| element of the rotation matrix (DTrack prints 6 decimals: ~1e-6)"""


DEFAULT_LIMITS = Limits()


@dataclass(frozen=True, slots=True)
class Body:
    """One body of a ``6d`` line.

    ``position_mm`` and ``rotation`` give ``body2sensor``; ``rotation`` is the
    nearest proper rotation to the matrix on the wire (its print rounding removed),
    or None when the body has a :attr:`problem`.
    """

    id: int
    quality: float
    position_mm: tuple[float, float, float]
    rotation: np.ndarray | None
    problem: str | None = None

    @property
    def valid(self) -> bool:
        return self.problem is None

    def pose(self) -> np.ndarray:
        """``body2sensor`` as a 4×4 transform (mm); ValueError for a body with a problem."""
        if self.rotation is None:
            raise ValueError(f"body {self.id} has no pose: {self.problem}")
        T = np.eye(4)
        T[:3, :3] = self.rotation
        T[:3, 3] = self.position_mm
        return T


@dataclass(frozen=True, slots=True)
class Datagram:
    """A parsed datagram: the values of its ``fr``, ``ts``, ``6dcal`` lines (None if
    absent) and the bodies of its ``6d`` line by id (``has_6d`` False without one)."""

    frame: int | None
    timestamp_s: float | None
    calibrated: int | None
    bodies: dict[int, Body] = field(default_factory=dict)
    has_6d: bool = False
    ignored: tuple[str, ...] = ()
    """identifiers of the lines not interpreted (``3d``, ``6df2``, …)"""


# -- parsing ----------------------------------------------------------------------------


def parse_datagram(data: bytes, limits: Limits = DEFAULT_LIMITS) -> Datagram:
    """Parse one datagram of DTrack ASCII output.

    :raises MalformedDatagram: not ASCII, no ``fr``/``ts``/``6dcal``/``6d`` line, a
        line that does not start with an identifier, a known line twice or not
        following its grammar (the reason names the line).
    """
    try:
        return _parse_datagram(data, limits)
    except MalformedDatagram:
        raise
    except (ArithmeticError, ValueError, TypeError) as exc:  # a safety net: never a crash
        raise MalformedDatagram(f"unusable datagram: {type(exc).__name__}: {exc}"[:200]) from None


def _parse_datagram(data: bytes, limits: Limits) -> Datagram:
    if not data:
        raise MalformedDatagram("empty datagram")
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError as exc:
        raise MalformedDatagram(f"not ASCII text (byte {exc.start})") from None
    frame: int | None = None
    ts: float | None = None
    calibrated: int | None = None
    bodies: dict[int, Body] | None = None
    seen: set[str] = set()
    ignored: list[str] = []
    for number, line in enumerate(_LINES.split(text), start=1):
        line = line.strip(" \t\0")
        if not line:
            continue
        ident, _, rest = line.partition(" ")
        where = f"line {number} ({ident[:12]!r})"
        if not _IDENT.match(ident):
            raise MalformedDatagram(f"{where}: does not start with a DTrack identifier")
        if ident not in KNOWN:
            ignored.append(ident)
            continue
        if ident in seen:
            raise MalformedDatagram(f"{where}: a second {ident!r} line")
        seen.add(ident)
        if ident == "fr":
            frame = _count(rest, where, "frame counter")
        elif ident == "ts":
            ts = _number(rest.strip(), where, "timestamp")
            if not (math.isfinite(ts) and ts >= 0.0):
                raise MalformedDatagram(f"{where}: timestamp {rest.strip()!r} is not a time ≥ 0")
        elif ident == "6dcal":
            calibrated = _count(rest, where, "number of calibrated bodies")
        else:
            bodies = _parse_6d(rest, where, limits)
    if not seen:
        idents = ", ".join(sorted(set(ignored))) or "none"
        raise MalformedDatagram(f"no fr, ts, 6dcal or 6d line (identifiers: {idents})")
    return Datagram(
        frame=frame,
        timestamp_s=ts,
        calibrated=calibrated,
        bodies=bodies or {},
        has_6d=bodies is not None,
        ignored=tuple(ignored),
    )


MAX_DIGITS = 20
"""Longest unsigned integer accepted (a 64-bit counter has 20 digits)."""
MAX_TOKEN = 64
"""Longest number token accepted (DTrack prints at most a few dozen characters)."""


def _count(text: str, where: str, what: str) -> int:
    tok = text.strip()
    if not (tok.isdigit() and tok.isascii()):
        raise MalformedDatagram(f"{where}: {what} {tok[:20]!r} is not an unsigned integer")
    if len(tok) > MAX_DIGITS:
        raise MalformedDatagram(f"{where}: {what} has {len(tok)} digits (at most {MAX_DIGITS})")
    return int(tok)


def _number(tok: str, where: str, what: str) -> float:
    """A float token; ``nan``/``inf`` parse (the caller decides), other text does not."""
    if "_" in tok or len(tok) > MAX_TOKEN:  # float() would accept digit separators
        raise MalformedDatagram(f"{where}: {what} {tok[:20]!r} is not a number")
    try:
        return float(tok)
    except ValueError:
        raise MalformedDatagram(f"{where}: {what} {tok[:20]!r} is not a number") from None


def _blocks(text: str, where: str) -> list[str]:
    out: list[str] = []
    pos = 0
    for m in _BLOCK.finditer(text):
        between = text[pos : m.start()].strip()
        if between:
            raise MalformedDatagram(f"{where}: {between[:20]!r} outside a [...] block")
        out.append(m.group(1))
        pos = m.end()
    tail = text[pos:].strip()
    if tail:
        raise MalformedDatagram(f"{where}: {tail[:20]!r} outside a [...] block")
    return out


def _parse_6d(rest: str, where: str, limits: Limits) -> dict[int, Body]:
    head, bracket, tail = rest.strip().partition("[")
    n = _count(head, where, "number of bodies")
    blocks = _blocks(bracket + tail, where) if bracket else []
    if len(blocks) != 3 * n:
        raise MalformedDatagram(
            f"{where}: {n} bodies announced but {len(blocks)} blocks (3 per body: "
            "[id qu][sx sy sz η θ φ][b0..b8])"
        )
    bodies: dict[int, Body] = {}
    twice: set[int] = set()
    for k in range(n):
        body = _parse_body(blocks[3 * k : 3 * k + 3], f"{where} body {k + 1} of {n}", limits)
        if body.id in bodies:
            twice.add(body.id)
        bodies[body.id] = body
    for i in twice:
        b = bodies[i]
        bodies[i] = Body(i, b.quality, b.position_mm, None, f"id {i} appears twice in the 6d line")
    return bodies


def _values(block: str, count: int, where: str, what: str) -> list[float]:
    toks = block.split()
    if len(toks) != count:
        raise MalformedDatagram(f"{where}: block {what} has {len(toks)} values, expected {count}")
    return [_number(t, where, what) for t in toks]


def _parse_body(blocks: list[str], where: str, limits: Limits) -> Body:
    toks = blocks[0].split()
    if len(toks) != 2:
        raise MalformedDatagram(f"{where}: block [id qu] has {len(toks)} values, expected 2")
    body_id = _count(toks[0], where, "body id")
    quality = _number(toks[1], where, "quality")
    loc = _values(blocks[1], 6, where, "[sx sy sz η θ φ]")
    mat = _values(blocks[2], 9, where, "[b0..b8]")
    position = (loc[0], loc[1], loc[2])
    problem = _pose_problem(quality, loc, mat, limits)
    if problem is not None:
        return Body(body_id, quality, position, None, problem)
    c0, c1, c2 = mat[0:3], mat[3:6], mat[6:9]  # the columns of R (column-wise on the wire)
    err = max(
        abs(_dot(c0, c0) - 1.0),
        abs(_dot(c1, c1) - 1.0),
        abs(_dot(c2, c2) - 1.0),
        abs(_dot(c0, c1)),
        abs(_dot(c0, c2)),
        abs(_dot(c1, c2)),
    )
    if err > limits.orthonormal_tol:
        return Body(
            body_id,
            quality,
            position,
            None,
            f"rotation matrix not orthonormal (|RᵀR − I| {err:.2g})",
        )
    det = (
        c0[0] * (c1[1] * c2[2] - c1[2] * c2[1])
        - c0[1] * (c1[0] * c2[2] - c1[2] * c2[0])
        + c0[2] * (c1[0] * c2[1] - c1[1] * c2[0])
    )
    if det < 0:
        return Body(body_id, quality, position, None, "rotation matrix is a reflection (det −1)")
    R = np.array(_polar_columns(mat), dtype=float).reshape(3, 3).T
    return Body(body_id, quality, position, R)


def _dot(a: list[float], b: list[float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _pose_problem(quality: float, loc: list[float], mat: list[float], limits: Limits) -> str | None:
    if not math.isfinite(quality):
        return "quality is NaN or infinite"
    if not all(math.isfinite(v) for v in loc) or not all(math.isfinite(v) for v in mat):
        return "NaN or infinite value in the pose"
    far = max(abs(loc[0]), abs(loc[1]), abs(loc[2]))
    if far > limits.max_range_mm:
        return f"position {far:.0f} mm from the origin on an axis (max_range_mm {limits.max_range_mm:g})"
    return None


def nearest_rotation(R: np.ndarray) -> np.ndarray:
    """The proper rotation nearest to ``R``, a rotation matrix up to print rounding
    (|RᵀR − I| ≤ 1e-3, det > 0): two steps of the Newton iteration of the polar
    decomposition, ``R ← R·(3I − RᵀR)/2``, each squaring the error (1e-6 → 1e-24)."""
    cols = [float(v) for v in np.asarray(R, dtype=float).T.reshape(9)]
    return np.array(_polar_columns(cols)).reshape(3, 3).T


def _polar_columns(m: list[float]) -> list[float]:
    """:func:`nearest_rotation` on the 9 values of a matrix listed column by column
    (plain floats: 4× faster than numpy on a 3×3)."""
    for _ in range(2):
        a0, a1, a2, b0, b1, b2, c0, c1, c2 = m
        # N = (3I − RᵀR)/2 (symmetric); column j of R·N is Σ_k column_k · N[k][j]
        n00 = 1.5 - 0.5 * (a0 * a0 + a1 * a1 + a2 * a2)
        n11 = 1.5 - 0.5 * (b0 * b0 + b1 * b1 + b2 * b2)
        n22 = 1.5 - 0.5 * (c0 * c0 + c1 * c1 + c2 * c2)
        n01 = -0.5 * (a0 * b0 + a1 * b1 + a2 * b2)
        n02 = -0.5 * (a0 * c0 + a1 * c1 + a2 * c2)
        n12 = -0.5 * (b0 * c0 + b1 * c1 + b2 * c2)
        m = [
            a0 * n00 + b0 * n01 + c0 * n02,
            a1 * n00 + b1 * n01 + c1 * n02,
            a2 * n00 + b2 * n01 + c2 * n02,
            a0 * n01 + b0 * n11 + c0 * n12,
            a1 * n01 + b1 * n11 + c1 * n12,
            a2 * n01 + b2 * n11 + c2 * n12,
            a0 * n02 + b0 * n12 + c0 * n22,
            a1 * n02 + b1 * n12 + c1 * n22,
            a2 * n02 + b2 * n12 + c2 * n22,
        ]
    return m


# -- angles -----------------------------------------------------------------------------


def matrix_from_angles(eta_deg: float, theta_deg: float, phi_deg: float) -> np.ndarray:
    """The rotation of DTrack's angles η, θ, φ (deg): ``R = Rx(φ)·Ry(θ)·Rz(η)``."""
    e, t, p = (math.radians(a) for a in (eta_deg, theta_deg, phi_deg))
    ce, se, ct, st, cp, sp = (
        math.cos(e),
        math.sin(e),
        math.cos(t),
        math.sin(t),
        math.cos(p),
        math.sin(p),
    )
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
    Ry = np.array([[ct, 0.0, st], [0.0, 1.0, 0.0], [-st, 0.0, ct]])
    Rz = np.array([[ce, -se, 0.0], [se, ce, 0.0], [0.0, 0.0, 1.0]])
    return Rx @ Ry @ Rz


def angles_from_matrix(R: np.ndarray) -> tuple[float, float, float]:
    """DTrack's η, θ, φ (deg) of a rotation (inverse of :func:`matrix_from_angles`;
    θ in ±90°, η and φ in ±180°; in gimbal lock, θ = ±90°, η takes the rotation)."""
    R = np.asarray(R, dtype=float)
    theta = math.atan2(float(R[0, 2]), math.hypot(float(R[0, 0]), float(R[0, 1])))
    eta = math.atan2(-float(R[0, 1]), float(R[0, 0]))  # 0 in exact gimbal lock
    # φ from what η and θ leave, Rx(φ) = R·Rz(η)ᵀ·Ry(θ)ᵀ: consistent even where η
    # is ill-conditioned (θ near ±90°), since there φ and η compensate each other
    e, t = eta, theta
    ce, se, ct, st = math.cos(e), math.sin(e), math.cos(t), math.sin(t)
    Rz_t = np.array([[ce, se, 0.0], [-se, ce, 0.0], [0.0, 0.0, 1.0]])
    Ry_t = np.array([[ct, 0.0, -st], [0.0, 1.0, 0.0], [st, 0.0, ct]])
    M = R @ Rz_t @ Ry_t
    phi = math.atan2(float(M[2, 1]), float(M[1, 1]))
    return math.degrees(eta), math.degrees(theta), math.degrees(phi)


# -- encoding ---------------------------------------------------------------------------


def encode_datagram(
    *,
    frame: int | None,
    timestamp_s: float | None,
    bodies: Sequence[tuple[int, float, np.ndarray]],
    calibrated: int | None = None,
) -> bytes:
    """A datagram of DTrack ASCII output: ``fr``, ``ts``, ``6dcal`` (each if given)
    and a ``6d`` line with ``bodies`` = ``(id, quality, body2sensor 4×4 mm)``, printed
    with the manual's precision (position 0.001 mm, angles 0.0001°, matrix 1e-6).
    Lines end with CR LF. A pose may hold NaN (fault injection): it is printed as
    ``nan``."""
    lines: list[str] = []
    if frame is not None:
        lines.append(f"fr {int(frame)}")
    if timestamp_s is not None:
        lines.append(f"ts {timestamp_s:.6f}")
    if calibrated is not None:
        lines.append(f"6dcal {int(calibrated)}")
    parts = [f"6d {len(bodies)}"]
    for body_id, quality, T in bodies:
        R = np.asarray(T, dtype=float)[:3, :3]
        s = np.asarray(T, dtype=float)[:3, 3]
        if np.all(np.isfinite(R)):
            eta, theta, phi = angles_from_matrix(R)
        else:
            eta = theta = phi = math.nan
        b = R.T.reshape(9)  # column-wise
        parts.append(
            f"[{int(body_id)} {quality:.3f}]"
            f"[{s[0]:.3f} {s[1]:.3f} {s[2]:.3f} {eta:.4f} {theta:.4f} {phi:.4f}]"
            "[" + " ".join(f"{v:.6f}" for v in b) + "]"
        )
    lines.append(" ".join(parts[:1]) + (" " + "".join(parts[1:]) if len(parts) > 1 else ""))
    return ("\r\n".join(lines) + "\r\n").encode("ascii")
