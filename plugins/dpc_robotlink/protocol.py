"""The command-channel protocol (version 1): ASCII lines over TCP.

A request is ``<seq> <COMMAND> [argument …]\\n``; its reply ``<seq> OK [field …]\\n``
or ``<seq> ERR <code> <text>\\n``. One request at a time; ``seq`` counts from 1 and
the reply echoes it. A line is at most :data:`MAX_LINE` bytes (RAPID's
``SocketReceive \\Str`` takes 80 characters per call, EKI's STREAM element is sized in
the EKI config: both receive a line in a few pieces). Numbers are decimal, poses six
numbers ``X Y Z A B C``: mm and degrees, A about Z, B about Y, C about X
(``R = Rz(A)·Ry(B)·Rx(C)``: KUKA's A, B, C; ABB's ``OrientZYX(A, B, C)``), which are
Fanuc's R, P, W.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dpc.spatial import matrix_to_wpr, pose_from_xyzwpr

VERSION = 1
MAX_LINE = 256
COMMANDS = (
    "HELLO",  # version → OK version controller-id
    "POSE",  # TOOL | FLANGE | TCP → OK X Y Z A B C
    "MOVE_TO",  # pose of the tool in the user frame → OK when there (FINE)
    "MOVE_TOOL",  # offset in the tool frame → OK when there
    "SET_TCP",  # tool2flange → OK
    "JOG",  # TIP X Y Z A B C | APPROACH standoff part hole → OK when the operator is done
    "TRACK_START",  # enter the correction mode at the current point → OK when active
    "TRACK_STOP",  # leave it → OK when left
    "STATUS",  # → OK state message…  (state: IDLE, TRACKING, BUSY, STOPPED)
    "BYE",
    # paths (dpc_robotlink.path_wire): reach checks, a path's motions, its run and end
    "REACH",  # X Y Z A B C → OK when the controller can reach the pose
    "PATH_BEGIN",  # X Y Z A B C: a new path from this (the current) pose
    "PATH_LIN",  # X Y Z A B C: a linear motion to this pose
    "PATH_CIRC",  # aux X Y Z A B C, end X Y Z A B C, angle: a circular motion
    "PATH_RUN",  # speed accel dwell CONST|PATH → OK lead_s when the motions started
    "PATH_STREAM",  # mm/s deg/s mm: the PC streams the path's poses (EGM pose mode)
    "PATH_END",  # [FORCE]: leave the path mode (FORCE: stop on the path now)
)
ERRORS = {
    1: "SYNTAX",
    2: "UNKNOWN",
    3: "STATE",  # not allowed now (tracking, busy, stopped)
    4: "UNREACHABLE",
    5: "STOPPED",  # the robot stopped (its message follows)
    6: "FAILED",
}


class LinkProtocolError(ValueError):
    """A line that is not the protocol (too long, not ASCII, wrong field count …)."""


@dataclass(frozen=True)
class Request:
    seq: int
    command: str
    args: tuple[str, ...]


@dataclass(frozen=True)
class Reply:
    seq: int
    ok: bool
    fields: tuple[str, ...]
    code: int = 0

    @property
    def text(self) -> str:
        return " ".join(self.fields)


def _words(line: bytes) -> list[str]:
    if len(line) > MAX_LINE:
        raise LinkProtocolError(f"line of {len(line)} bytes (at most {MAX_LINE})")
    try:
        text = line.decode("ascii")
    except UnicodeDecodeError:
        raise LinkProtocolError("not ASCII") from None
    if any(ord(c) < 32 and c not in "\r\n\t" for c in text):
        raise LinkProtocolError("control characters in the line")
    words = text.split()
    if not words:
        raise LinkProtocolError("empty line")
    return words


def _seq(word: str) -> int:
    if not word.isdigit() or len(word) > 10:
        raise LinkProtocolError(f"sequence number {word[:16]!r} is not a number")
    return int(word)


def number(word: str) -> float:
    """A finite decimal number, else LinkProtocolError."""
    try:
        v = float(word)
    except ValueError:
        raise LinkProtocolError(f"{word[:16]!r} is not a number") from None
    if not math.isfinite(v):
        raise LinkProtocolError(f"{word!r} is not finite")
    return v


def encode_request(seq: int, command: str, args: Sequence[object] = ()) -> bytes:
    """A request line (``\\n``-terminated); numbers with 4 decimals."""
    if command not in COMMANDS:
        raise LinkProtocolError(f"unknown command {command!r}")
    parts = [str(int(seq)), command, *(_fmt(a) for a in args)]
    line = (" ".join(parts) + "\n").encode("ascii")
    if len(line) > MAX_LINE:
        raise LinkProtocolError(f"request of {len(line)} bytes (at most {MAX_LINE})")
    return line


def _fmt(value: object) -> str:
    if isinstance(value, float | np.floating):
        if not math.isfinite(float(value)):
            raise LinkProtocolError(f"refusing to send {value!r}")
        return f"{float(value):.4f}"
    text = str(value)
    if not text or any(c.isspace() for c in text):
        raise LinkProtocolError(f"argument {text!r} is empty or has blanks")
    return text


def decode_request(line: bytes) -> Request:
    words = _words(line)
    if len(words) < 2:
        raise LinkProtocolError("a request is <seq> <COMMAND> …")
    if words[1] not in COMMANDS:
        raise LinkProtocolError(f"unknown command {words[1][:16]!r}")
    return Request(_seq(words[0]), words[1], tuple(words[2:]))


def encode_reply(seq: int, ok: bool, fields: Sequence[object] = (), code: int = 0) -> bytes:
    parts = [str(int(seq)), "OK" if ok else "ERR"]
    if not ok:
        parts.append(str(int(code)))
    # an error's text on one line (a message with a hint spans two)
    parts += [_fmt(f) for f in fields] if ok else [" ".join(str(f).split()) for f in fields]
    line = " ".join(parts)
    data = (line + "\n").encode("ascii", errors="replace")
    return data[: MAX_LINE - 1].rstrip(b"\n") + b"\n"


def decode_reply(line: bytes) -> Reply:
    words = _words(line)
    if len(words) < 2 or words[1] not in ("OK", "ERR"):
        raise LinkProtocolError("a reply is <seq> OK|ERR …")
    seq = _seq(words[0])
    if words[1] == "OK":
        return Reply(seq, True, tuple(words[2:]))
    if len(words) < 3 or not words[2].isdigit():
        raise LinkProtocolError("an ERR reply carries a code")
    return Reply(seq, False, tuple(words[3:]), int(words[2]))


def pose_args(T: np.ndarray) -> tuple[float, ...]:
    """``X Y Z A B C`` (mm, deg; A about Z, B about Y, C about X) of a transform."""
    w, p, r = matrix_to_wpr(T[:3, :3])
    return (float(T[0, 3]), float(T[1, 3]), float(T[2, 3]), r, p, w)


def pose_from_args(words: Sequence[str]) -> np.ndarray:
    """The transform of six words ``X Y Z A B C`` (LinkProtocolError when not six
    finite numbers)."""
    if len(words) != 6:
        raise LinkProtocolError(f"a pose is six numbers X Y Z A B C, got {len(words)}")
    x, y, z, a, b, c = (number(w) for w in words)
    return pose_from_xyzwpr((x, y, z, c, b, a))
