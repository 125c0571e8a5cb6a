"""The dpc ↔ Fanuc DPM wire protocol, version 1 (see ``README.md`` beside this file
for the byte layouts, which the tests check against the tables here).

TCP, big-endian, fixed-size packets made of 32-bit words (what a KAREL program reads
and writes in unformatted mode):

- **command** (PC → robot): 64 bytes, magic ``b"DPCM"``;
- **status** (robot → PC): 96 bytes, magic ``b"DPCS"``; every command is answered by
  exactly one status, whose ``ack`` is the command's ``seq``.

Both start with the same 16-byte header (magic, version, type, length, flags, seq),
frozen across protocol versions so that a receiver can always tell a wrong version
from garbage, and end with a check word (the XOR of all preceding words).

Numbers are fixed-point ``int32`` in units of 0.1 µm (1e-4 mm) and 1e-4 degree. The
word ``0x80000000`` (``NAN_WORD``) is *not a number*: an encoder never writes it for
a command value (it refuses non-finite numbers), the controller writes it for a
position it does not know, and a decoder rejects it wherever a number is required.

This module is pure Python (``struct``), imports nothing heavy and knows no socket;
:func:`read_packet` frames a byte stream given a ``recv_exact`` callable.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import IntEnum, IntFlag

from dpc.errors import DeviceError

VERSION = 1
"""The protocol version this module speaks."""

COMMAND_MAGIC = b"DPCM"
STATUS_MAGIC = b"DPCS"

SCALE = 10_000
"""Fixed-point scale: 1 unit = 1e-4 mm or 1e-4 degree."""
NAN_WORD = -(2**31)
"""The int32 value meaning 'not a number' (0x80000000)."""
MAX_WORD = 2**31 - 1
MAX_VALUE = MAX_WORD / SCALE
"""Largest magnitude a fixed-point field holds (≈ 214 748 mm or degrees)."""

TEXT_SIZE = 12

HEADER = struct.Struct(">4sHHHHI")
COMMAND = struct.Struct(">4sHHHHIii6i12sI")
STATUS = struct.Struct(">4sHHHHIIII6i6i4siiII")
HEADER_SIZE = HEADER.size  # 16
COMMAND_SIZE = COMMAND.size  # 64
STATUS_SIZE = STATUS.size  # 96
MAX_PACKET_SIZE = max(COMMAND_SIZE, STATUS_SIZE)


class CommandType(IntEnum):
    """PC → robot packet types."""

    HELLO = 1
    """Version handshake; must be the first packet of a connection. arg0: the
    watchdog (ms) the controller should apply; arg1: the client's protocol version."""
    HEARTBEAT = 2
    """Keeps the link alive; answered with a status."""
    GET_STATUS = 3
    """Status with the pose selected by arg0 (a :class:`PoseKind`)."""
    OFFSET = 4
    """An incremental offset: values = x, y, z (mm), w, p, r (deg); arg0 = frame
    (:class:`Frame`). Only during stationary tracking."""
    START_TRACKING = 5
    """Run the tracking routine: back off arg1 µm along tool −Z, ``Track DPM[n]``,
    linear FINE move to the tracking point (values, or the current position with
    flag AT_CURRENT), DO[1] on at arrival."""
    STOP_TRACKING = 6
    """The sync signal: tracking ends, the program goes on. Refused while offsets
    are pending unless flag FORCE (which discards them)."""
    MOVE_TO = 7
    """Joint move, FINE, to values = tool pose X, Y, Z, W, P, R in the user frame."""
    MOVE_TOOL = 8
    """Linear move, FINE, by values = an offset in the tool frame (Tool_Offset)."""
    SET_TCP = 9
    """Set the active tool frame to values = tool2flange X, Y, Z, W, P, R."""
    IO_WRITE = 10
    """Write digital output arg0 (2..16; DO[1] belongs to the tracking routine) to arg1 (0/1)."""
    JOG = 11
    """Ask the operator to jog to a teaching target: arg0 = :class:`JogKind`; values =
    point X, Y, Z and W, P, R (tip on point) or values[0] = standoff mm (hole
    approach); text = ``part/hole``."""
    RESET = 12
    """Clear the active alarm (the pendant's RESET)."""
    BYE = 13
    """Orderly close: answered, then the controller closes the connection."""
    PATH_POINT = 14
    """Path mode: store point arg0 (1..:data:`MAX_PATH_POINTS`) of the path buffer,
    values = tool pose X, Y, Z, W, P, R in the user frame, arg1 = its motion
    (:class:`PathMotion`). Refused while a motion, tracking or a path runs, or when the
    pose is out of reach (``UNREACHABLE``, detail: the point index)."""
    PATH_RUN = 15
    """Path mode: run the stored points 1..arg0 from the current pose (which must be
    the path's start) as ``L``/``C`` motion statements inside ``Track DPM[2]`` (modal
    DPM, user frame), after a dwell of arg1 ms with the schedule on; values[0] = speed
    (mm/s), values[1] = peak acceleration (mm/s²), values[2] = the corner blending of a
    tangent orientation (mm, :class:`dpc.pathfollow.geometry.PosePath`). Offsets are accepted from the
    answer on; the status's ``detail`` then carries the schedule time (ms)."""
    PATH_END = 16
    """Path mode: ``Track End``, modal DPM off. Refused while the path moves or
    offsets are pending, unless flag FORCE: the robot stops on the path (a controlled
    hold) and the queued offsets are discarded."""
    CHECK_POSE = 17
    """Is values = a tool pose in the user frame within reach (joint limits, the
    robot's configuration)? Answered REJECTED ``UNREACHABLE`` when not; nothing moves."""


class StatusType(IntEnum):
    """Robot → PC packet types: ``0x80 | command type`` answers that command."""

    HELLO = 0x81
    """Answer to HELLO; its 'pending' block carries the controller's limits (see README)."""
    HEARTBEAT = 0x82
    GET_STATUS = 0x83
    OFFSET = 0x84
    START_TRACKING = 0x85
    STOP_TRACKING = 0x86
    MOVE_TO = 0x87
    MOVE_TOOL = 0x88
    SET_TCP = 0x89
    IO_WRITE = 0x8A
    JOG = 0x8B
    RESET = 0x8C
    BYE = 0x8D
    PATH_POINT = 0x8E
    PATH_RUN = 0x8F
    PATH_END = 0x90
    CHECK_POSE = 0x91
    FATAL = 0xFF
    """The controller could not read a packet (framing, version): it closes the link."""


def reply_type(command: CommandType) -> StatusType:
    return StatusType(0x80 | int(command))


class CommandFlag(IntFlag):
    NONE = 0
    FORCE = 1
    """STOP_TRACKING: discard pending offsets."""
    AT_CURRENT = 2
    """START_TRACKING: the tracking point is the current position (values ignored)."""


COMMAND_FLAGS_MASK = int(CommandFlag.FORCE | CommandFlag.AT_CURRENT)


class State(IntFlag):
    """Bits of the status ``state`` word."""

    NONE = 0
    TRACKING = 1
    """Stationary tracking: the robot waits at the tracking point (DO[1] on); offsets accepted."""
    PENDING = 2
    """Offsets queued or not yet executed."""
    BUSY = 4
    """A motion or program command is running."""
    ALARM = 8
    """A controller alarm is active (facility, code); commands that move are refused."""
    REJECTED = 16
    """The command answered was rejected, not executed (facility ``DPC``, code, detail)."""
    SYNC = 32
    """The sync input is on (tracking ending)."""
    PATH = 64
    """Path mode: modal DPM along a path is on (PATH_RUN until PATH_END); offsets
    accepted. With BUSY: the path still moves."""


STATE_MASK = int(
    State.TRACKING
    | State.PENDING
    | State.BUSY
    | State.ALARM
    | State.REJECTED
    | State.SYNC
    | State.PATH
)


class PoseKind(IntEnum):
    """Which pose a status carries."""

    TOOL = 0
    """tool2uframe: the TCP in the user frame (commanded, including executed offsets)."""
    FLANGE = 1
    """flange2uframe (tool frame 0)."""
    TCP = 2
    """tool2flange: the active tool frame."""


class Frame(IntEnum):
    """Frame of an OFFSET."""

    UFRAME = 0
    TOOL = 1


class JogKind(IntEnum):
    TIP_ON_POINT = 1
    HOLE_APPROACH = 2


class PathMotion(IntEnum):
    """The motion statement a PATH_POINT belongs to (arg1)."""

    LINE = 1
    """``L PR[i]``: a straight line from the previous point to this one."""
    CIRCLE_VIA = 2
    """``C PR[i] PR[i+1]``: the via point of a circular arc (the next point is its end)."""
    CIRCLE_END = 3
    """The end point of the circular arc whose via point is the previous point."""


MAX_PATH_POINTS = 64
"""Points the path buffer holds (PR[101..164] on the controller)."""

FEATURE_PATH = 1
"""Bit of the HELLO answer's feature word: the server offers the path mode
(PATH_POINT, PATH_RUN, PATH_END, CHECK_POSE). A server without it answers 0 there."""


class ErrorCode(IntEnum):
    """Codes of facility ``DPC``: why the controller's server (or the client)
    rejected a packet. ``detail`` adds a number where it helps."""

    BAD_MAGIC = 1
    VERSION = 2
    LENGTH = 3
    CHECKSUM = 4
    UNKNOWN_TYPE = 5
    SEQUENCE = 6
    LIMIT = 7
    NOT_A_NUMBER = 8
    NOT_TRACKING = 9
    FRAME = 10
    BUSY = 11
    PENDING = 12
    NO_HELLO = 13
    BAD_FIELD = 14
    WATCHDOG = 15
    ALARM_ACTIVE = 16
    FAILED = 17
    QUEUE_FULL = 18
    UNREACHABLE = 19


ERROR_TEXT: dict[int, str] = {
    ErrorCode.BAD_MAGIC: "bad magic (not a dpc packet)",
    ErrorCode.VERSION: "wrong protocol version (detail: the receiver's version)",
    ErrorCode.LENGTH: "short or oversized packet (detail: the length expected)",
    ErrorCode.CHECKSUM: "check word mismatch (corrupted packet)",
    ErrorCode.UNKNOWN_TYPE: "unknown packet type",
    ErrorCode.SEQUENCE: "sequence gap (detail: the sequence number expected)",
    ErrorCode.LIMIT: "offset beyond the controller's limits (detail: 1 = position, 2 = orientation, "
    "3 = the path's accumulated offset beyond the DPM schedule's)",
    ErrorCode.NOT_A_NUMBER: "not a number where a number is required (detail: the field index)",
    ErrorCode.NOT_TRACKING: "offset outside stationary tracking (DO[1] is off)",
    ErrorCode.FRAME: "offset frame not the DPM schedule's frame (UFRAME)",
    ErrorCode.BUSY: "busy: a motion runs, or tracking is active",
    ErrorCode.PENDING: "sync refused: offsets are pending (use FORCE to discard them)",
    ErrorCode.NO_HELLO: "the first packet of a connection must be HELLO",
    ErrorCode.BAD_FIELD: "invalid field value (detail: the field index)",
    ErrorCode.WATCHDOG: "watchdog: no packet from the PC in time; offsets discarded",
    ErrorCode.ALARM_ACTIVE: "refused: a controller alarm is active (RESET first)",
    ErrorCode.FAILED: "the program step failed",
    ErrorCode.QUEUE_FULL: "offset queue full",
    ErrorCode.UNREACHABLE: "pose out of the robot's reach (detail: the path point, 0 for CHECK_POSE)",
}

DPC_FACILITY = "DPC"

ALARM_TEXT: dict[str, str] = {
    "DPMO-005": "zero-distance tracking motion: stationary tracking needs a move to the tracking point",
    "SRVO-001": "operator panel E-stop",
    "SRVO-002": "teach pendant E-stop",
    "MOTN-017": "limit error: position not reachable",
    "INTP-105": "program paused by the operator",
}
"""Short texts for alarm codes the emulator posts (the controller's alarm manual is authoritative)."""


class ProtocolError(DeviceError):
    """A packet that must not be used: why (``code``, an :class:`ErrorCode`) and a
    clear message. ``fatal`` means the byte stream cannot be trusted any more (the
    link must be closed)."""

    def __init__(
        self, code: ErrorCode, message: str, *, detail: int = 0, seq: int = 0, fatal: bool = False
    ) -> None:
        super().__init__(f"protocol: {message} [DPC-{int(code):03d}]")
        self.code = ErrorCode(code)
        self.detail = detail
        self.seq = seq
        self.fatal = fatal


FATAL_CODES = frozenset(
    {
        ErrorCode.BAD_MAGIC,
        ErrorCode.VERSION,
        ErrorCode.LENGTH,
        ErrorCode.CHECKSUM,
        ErrorCode.UNKNOWN_TYPE,
        ErrorCode.SEQUENCE,
        ErrorCode.NO_HELLO,
    }
)
"""Rejections after which the stream cannot be trusted: the receiver closes the link."""


# --- fixed point -------------------------------------------------------------------


def to_fixed(value: float, name: str = "value") -> int:
    """mm or deg → int32 units of 1e-4; ProtocolError for NaN, ±inf or out of range."""
    v = float(value)
    if not math.isfinite(v):
        raise ProtocolError(ErrorCode.NOT_A_NUMBER, f"{name} is {v!r}: not a finite number")
    q = round(v * SCALE)
    if abs(q) > MAX_WORD:
        raise ProtocolError(
            ErrorCode.LIMIT, f"{name} = {v:g} is beyond the ±{MAX_VALUE:.0f} range of the wire"
        )
    return int(q)


def to_fixed_ceil(value: float) -> int:
    """Like :func:`to_fixed` but rounds away from zero: a non-zero pending offset
    never reads as zero."""
    v = float(value)
    if not math.isfinite(v):
        raise ProtocolError(ErrorCode.NOT_A_NUMBER, f"pending value is {v!r}")
    q = math.ceil(abs(v) * SCALE - 1e-9)
    if v != 0.0:
        q = max(q, 1)
    q = min(q, MAX_WORD)
    return int(math.copysign(q, v)) if q else 0


def from_fixed(word: int) -> float:
    return word / SCALE


def _xor_words(data: bytes) -> int:
    acc = 0
    for (w,) in struct.iter_unpack(">I", data):
        acc ^= w
    return acc


def check_word(body: bytes) -> int:
    """The check word of a packet body (everything before the check word)."""
    return _xor_words(body)


def _ascii(text: str) -> bytes:
    try:
        raw = text.encode("ascii")
    except UnicodeEncodeError:
        raise ProtocolError(ErrorCode.BAD_FIELD, f"text {text!r} is not ASCII") from None
    if len(raw) > TEXT_SIZE or b"\0" in raw:
        raise ProtocolError(
            ErrorCode.BAD_FIELD, f"text {text!r}: at most {TEXT_SIZE} ASCII characters, no NUL"
        )
    return raw.ljust(TEXT_SIZE, b"\0")


def _text(raw: bytes, seq: int) -> str:
    body, _, rest = raw.partition(b"\0")
    if rest.strip(b"\0") or any(b < 0x20 or b > 0x7E for b in body):
        raise ProtocolError(
            ErrorCode.BAD_FIELD, "text field is not NUL-padded printable ASCII", detail=10, seq=seq
        )
    return body.decode("ascii")


# --- packets ------------------------------------------------------------------------


Six = tuple[float, float, float, float, float, float]
ZERO6: Six = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Command:
    """A PC → robot packet. ``values`` in mm and degrees (see :class:`CommandType`)."""

    type: CommandType
    seq: int
    flags: int = 0
    arg0: int = 0
    arg1: int = 0
    values: Six = ZERO6
    text: str = ""
    version: int = VERSION


@dataclass(frozen=True)
class Status:
    """A robot → PC packet. ``pose`` is None when the controller wrote NAN_WORD."""

    type: StatusType
    seq: int
    ack: int
    state: int = 0
    io: int = 0
    pose: Six | None = ZERO6
    pending: Six = ZERO6
    pose_kind: int = PoseKind.TOOL
    facility: str = ""
    code: int = 0
    detail: int = 0
    version: int = VERSION

    def has(self, bit: State) -> bool:
        return bool(self.state & bit)

    @property
    def alarm(self) -> str | None:
        """``"FACI-NNN"`` of the active alarm or of the rejection, else None."""
        if not self.facility:
            return None
        return f"{self.facility}-{self.code:03d}"

    def do(self, n: int) -> bool:
        return bool(self.io >> (n - 1) & 1) if 1 <= n <= 16 else False

    def di(self, n: int) -> bool:
        return bool(self.io >> (15 + n) & 1) if 1 <= n <= 16 else False


def encode_command(cmd: Command) -> bytes:
    """The 64 bytes of a command; ProtocolError for values that cannot be sent
    (NaN, ±inf, out of range, bad text or fields)."""
    ctype = CommandType(cmd.type)
    if not 0 <= cmd.seq <= 0xFFFFFFFF:
        raise ProtocolError(ErrorCode.BAD_FIELD, f"seq {cmd.seq} out of range")
    if cmd.flags & ~COMMAND_FLAGS_MASK or cmd.flags < 0:
        raise ProtocolError(ErrorCode.BAD_FIELD, f"unknown flags 0x{cmd.flags:x}")
    if len(cmd.values) != 6:
        raise ProtocolError(ErrorCode.BAD_FIELD, f"expected six values, got {len(cmd.values)}")
    names = ("x", "y", "z", "w", "p", "r")
    words = [to_fixed(v, f"{ctype.name} {n}") for v, n in zip(cmd.values, names, strict=True)]
    for name, a in (("arg0", cmd.arg0), ("arg1", cmd.arg1)):
        if not -(2**31) <= a <= MAX_WORD:
            raise ProtocolError(ErrorCode.BAD_FIELD, f"{name} {a} out of the int32 range")
    body = COMMAND.pack(
        COMMAND_MAGIC,
        cmd.version,
        int(ctype),
        COMMAND_SIZE,
        int(cmd.flags),
        cmd.seq,
        cmd.arg0,
        cmd.arg1,
        *words,
        _ascii(cmd.text),
        0,
    )[:-4]
    return body + struct.pack(">I", check_word(body))


def encode_status(st: Status) -> bytes:
    """The 96 bytes of a status (``pose`` None → NAN_WORD; ``pending`` rounded away
    from zero, so that a non-zero pending offset never reads as zero)."""
    stype = StatusType(st.type)
    pose = [NAN_WORD] * 6 if st.pose is None else [to_fixed(v, "pose") for v in st.pose]
    pending = [to_fixed_ceil(v) for v in st.pending]
    fac = st.facility.encode("ascii")
    if len(fac) > 4:
        raise ProtocolError(
            ErrorCode.BAD_FIELD, f"facility {st.facility!r} is longer than 4 characters"
        )
    body = STATUS.pack(
        STATUS_MAGIC,
        st.version,
        int(stype),
        STATUS_SIZE,
        int(st.pose_kind),
        st.seq,
        st.ack,
        int(st.state),
        int(st.io),
        *pose,
        *pending,
        fac.ljust(4, b"\0"),
        int(st.code),
        int(st.detail),
        0,
        0,
    )[:-4]
    return body + struct.pack(">I", check_word(body))


def check_header(header: bytes, magic: bytes, size: int) -> tuple[int, int, int]:
    """Validate a 16-byte header: (version, type, seq). ProtocolError (fatal) for a
    wrong magic, version or declared length."""
    if len(header) != HEADER_SIZE:
        raise ProtocolError(
            ErrorCode.LENGTH,
            f"short header: {len(header)} of {HEADER_SIZE} bytes",
            detail=size,
            fatal=True,
        )
    got_magic, version, ptype, length, _flags, seq = HEADER.unpack(header)
    if got_magic != magic:
        raise ProtocolError(
            ErrorCode.BAD_MAGIC, f"bad magic {got_magic!r}, expected {magic!r}", fatal=True
        )
    if version != VERSION:
        raise ProtocolError(
            ErrorCode.VERSION,
            f"peer speaks protocol version {version}, this side speaks {VERSION}",
            detail=VERSION,
            seq=seq,
            fatal=True,
        )
    if length != size:
        what = "oversized" if length > size else "short"
        raise ProtocolError(
            ErrorCode.LENGTH,
            f"{what} packet: declares {length} bytes, expected {size}",
            detail=size,
            seq=seq,
            fatal=True,
        )
    return version, ptype, seq


def _frame(data: bytes, magic: bytes, size: int) -> tuple[int, int]:
    if len(data) < size:
        raise ProtocolError(
            ErrorCode.LENGTH, f"short packet: {len(data)} of {size} bytes", detail=size, fatal=True
        )
    if len(data) > size:
        raise ProtocolError(
            ErrorCode.LENGTH,
            f"oversized packet: {len(data)} bytes, expected {size}",
            detail=size,
            fatal=True,
        )
    _, ptype, seq = check_header(data[:HEADER_SIZE], magic, size)
    (check,) = struct.unpack(">I", data[-4:])
    if check != check_word(data[:-4]):
        raise ProtocolError(
            ErrorCode.CHECKSUM,
            f"check word 0x{check:08x} does not match the packet",
            seq=seq,
            fatal=True,
        )
    return ptype, seq


def decode_command(data: bytes) -> Command:
    """A command from exactly 64 bytes, or ProtocolError saying why not."""
    data = bytes(data)
    ptype, seq = _frame(data, COMMAND_MAGIC, COMMAND_SIZE)
    (_, version, _, _, flags, _, arg0, arg1, *rest) = COMMAND.unpack(data)
    words, text = rest[:6], rest[6]
    try:
        ctype = CommandType(ptype)
    except ValueError:
        raise ProtocolError(
            ErrorCode.UNKNOWN_TYPE, f"unknown command type {ptype}", seq=seq, fatal=True
        ) from None
    if flags & ~COMMAND_FLAGS_MASK:
        raise ProtocolError(ErrorCode.BAD_FIELD, f"unknown flags 0x{flags:04x}", detail=4, seq=seq)
    for i, w in enumerate(words):
        if w == NAN_WORD:
            raise ProtocolError(
                ErrorCode.NOT_A_NUMBER,
                f"{ctype.name}: value {i + 1} is not a number",
                detail=i + 1,
                seq=seq,
            )
    values = tuple(from_fixed(w) for w in words)
    return Command(ctype, seq, flags, arg0, arg1, values, _text(text, seq), version)  # type: ignore[arg-type]


def decode_status(data: bytes) -> Status:
    """A status from exactly 96 bytes, or ProtocolError saying why not."""
    data = bytes(data)
    ptype, seq = _frame(data, STATUS_MAGIC, STATUS_SIZE)
    (_, version, _, _, pose_kind, _, ack, state, io, *rest) = STATUS.unpack(data)
    pose_w, pend_w = rest[:6], rest[6:12]
    fac_raw, code, detail, reserved = rest[12], rest[13], rest[14], rest[15]
    try:
        stype = StatusType(ptype)
    except ValueError:
        raise ProtocolError(
            ErrorCode.UNKNOWN_TYPE, f"unknown status type 0x{ptype:02x}", seq=seq, fatal=True
        ) from None
    if state & ~STATE_MASK:
        raise ProtocolError(
            ErrorCode.BAD_FIELD, f"unknown state bits 0x{state:08x}", detail=8, seq=seq
        )
    if pose_kind not in PoseKind._value2member_map_:
        raise ProtocolError(
            ErrorCode.BAD_FIELD, f"unknown pose kind {pose_kind}", detail=5, seq=seq
        )
    if reserved:
        raise ProtocolError(ErrorCode.BAD_FIELD, "reserved word is not zero", detail=23, seq=seq)
    nan_pose = [w == NAN_WORD for w in pose_w]
    if any(nan_pose) and not all(nan_pose):
        raise ProtocolError(
            ErrorCode.NOT_A_NUMBER, "pose is partly not a number", detail=10, seq=seq
        )
    if NAN_WORD in pend_w:
        raise ProtocolError(
            ErrorCode.NOT_A_NUMBER, "pending offset is not a number", detail=16, seq=seq
        )
    body, _, pad = fac_raw.partition(b"\0")
    if pad.strip(b"\0") or any(not (0x41 <= b <= 0x5A or 0x30 <= b <= 0x39) for b in body):
        raise ProtocolError(
            ErrorCode.BAD_FIELD, f"facility {fac_raw!r} is not upper-case ASCII", detail=19, seq=seq
        )
    facility = body.decode("ascii")
    if bool(facility) != bool(state & (State.ALARM | State.REJECTED)):
        raise ProtocolError(
            ErrorCode.BAD_FIELD,
            "facility set without ALARM/REJECTED (or the reverse)",
            detail=19,
            seq=seq,
        )
    pose = None if nan_pose[0] else tuple(from_fixed(w) for w in pose_w)
    pending = tuple(from_fixed(w) for w in pend_w)
    return Status(
        stype,
        seq,
        ack,
        state,
        io,
        pose,
        pending,
        pose_kind,
        facility,
        code,
        detail,  # type: ignore[arg-type]
        version,
    )


def read_packet(recv_exact: Callable[[int], bytes], magic: bytes, size: int) -> bytes:
    """Read one packet from a stream: the header first (so that a wrong version or a
    lying length is reported as such, without waiting for bytes that never come),
    then the rest. ``recv_exact(n)`` returns exactly n bytes or raises."""
    header = recv_exact(HEADER_SIZE)
    check_header(header, magic, size)
    return header + recv_exact(size - HEADER_SIZE)


def describe(facility: str, code: int) -> str:
    """Human text of a ``FACI-NNN`` code."""
    if facility == DPC_FACILITY:
        return ERROR_TEXT.get(code, "unknown dpc server error")
    return ALARM_TEXT.get(f"{facility}-{code:03d}", "controller alarm")


def limits_block(
    max_offset_mm: float,
    max_offset_deg: float,
    max_mm_per_itp: float,
    max_deg_per_itp: float,
    itp_s: float,
    features: int = 0,
) -> Six:
    """The HELLO answer's 'pending' block: the controller's limits and ITP, and its
    feature bits (:data:`FEATURE_PATH`) as a whole number in the last value."""
    return (
        max_offset_mm,
        max_mm_per_itp,
        itp_s * 1000.0,
        max_offset_deg,
        max_deg_per_itp,
        float(features),
    )


@dataclass(frozen=True)
class Limits:
    """The controller's limits, as the HELLO answer reports them."""

    max_offset_mm: float
    max_offset_deg: float
    max_mm_per_itp: float
    max_deg_per_itp: float
    itp_s: float
    features: int = 0

    @classmethod
    def from_block(cls, block: Sequence[float]) -> Limits:
        return cls(block[0], block[3], block[1], block[4], block[2] / 1000.0, round(block[5]))

    @property
    def path_mode(self) -> bool:
        """The server offers the path mode (:data:`FEATURE_PATH`)."""
        return bool(self.features & FEATURE_PATH)


# --- field tables (the README's byte layouts are checked against these) ---------------

COMMAND_FIELDS: tuple[tuple[int, int, str, str], ...] = (
    (0, 4, "magic", "ASCII `DPCM`"),
    (4, 2, "version", "uint16, protocol version (1)"),
    (6, 2, "type", "uint16, command type"),
    (8, 2, "length", "uint16, packet length in bytes (64)"),
    (10, 2, "flags", "uint16, bit 0 FORCE, bit 1 AT_CURRENT"),
    (12, 4, "seq", "uint32, sequence number: 1 for HELLO, +1 for every further command"),
    (
        16,
        4,
        "arg0",
        "int32, per type: frame, pose kind, DO index, jog kind, watchdog ms, path point, points",
    ),
    (20, 4, "arg1", "int32, per type: DO value, backoff µm, client version, path motion, dwell ms"),
    (24, 24, "values", "6 × int32 X, Y, Z (1e-4 mm), W, P, R (1e-4 deg)"),
    (48, 12, "text", "ASCII, NUL-padded (JOG: `part/hole`)"),
    (60, 4, "check", "uint32, XOR of words 0..14"),
)

STATUS_FIELDS: tuple[tuple[int, int, str, str], ...] = (
    (0, 4, "magic", "ASCII `DPCS`"),
    (4, 2, "version", "uint16, protocol version (1)"),
    (6, 2, "type", "uint16, 0x80 + the command type answered; 0xFF FATAL"),
    (8, 2, "length", "uint16, packet length in bytes (96)"),
    (10, 2, "pose_kind", "uint16, 0 tool2uframe, 1 flange2uframe, 2 tool2flange"),
    (12, 4, "seq", "uint32, status sequence number: 1, 2, 3 … per connection"),
    (16, 4, "ack", "uint32, seq of the command answered (0 if none could be read)"),
    (
        20,
        4,
        "state",
        "uint32, bits: 0 TRACKING, 1 PENDING, 2 BUSY, 3 ALARM, 4 REJECTED, 5 SYNC, 6 PATH",
    ),
    (24, 4, "io", "uint32, bits 0..15 DO[1..16], bits 16..31 DI[1..16]"),
    (28, 24, "pose", "6 × int32 X, Y, Z (1e-4 mm), W, P, R (1e-4 deg); all 0x80000000: unknown"),
    (52, 24, "pending", "6 × int32 offsets not yet executed, rounded away from 0 (HELLO: limits)"),
    (
        76,
        4,
        "facility",
        "ASCII, NUL-padded: `DPC` (rejection) or the alarm facility (`DPMO`, `SRVO` …)",
    ),
    (80, 4, "code", "int32, error or alarm number (0: none)"),
    (
        84,
        4,
        "detail",
        "int32, error detail (expected seq, field index, version …); PATH: schedule time ms",
    ),
    (88, 4, "reserved", "uint32, 0"),
    (92, 4, "check", "uint32, XOR of words 0..22"),
)
