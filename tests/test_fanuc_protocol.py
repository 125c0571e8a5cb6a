"""The dpc ↔ Fanuc DPM wire protocol: byte layouts (also against the README),
round trips, every rejection the decoders make, and hypothesis fuzzing of the
decoders (they return a valid packet or raise ProtocolError, nothing else)."""

from __future__ import annotations

import math
import re
import struct
from pathlib import Path

import pytest
from dpc_fanuc import protocol as P
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dpc.errors import DeviceError

README = Path(P.__file__).with_name("README.md")
FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def offset(seq: int = 2, values=(1.5, -2.25, 0.0001, 0.5, -0.05, 2.0), **kw) -> P.Command:
    return P.Command(P.CommandType.OFFSET, seq, values=values, **kw)


def status(**kw) -> P.Status:
    base = dict(
        type=P.StatusType.GET_STATUS,
        seq=7,
        ack=9,
        state=int(P.State.TRACKING | P.State.PENDING),
        io=0x20001,
        pose=(300.0, 300.0, 250.0, 180.0, 0.0, -0.0001),
        pending=(0.2, 0.0, -0.0001, 0.0, 0.0, 0.05),
    )
    base.update(kw)
    return P.Status(**base)


def reframe(data: bytes, **fields: int) -> bytes:
    """Rewrite header fields (version, type, length) and fix the check word."""
    b = bytearray(data)
    for name, off in (("version", 4), ("type", 6), ("length", 8), ("flags", 10)):
        if name in fields:
            b[off : off + 2] = fields[name].to_bytes(2, "big")
    return fix_check(bytes(b))


def fix_check(data: bytes) -> bytes:
    return data[:-4] + P.check_word(data[:-4]).to_bytes(4, "big")


def set_word(data: bytes, index: int, value: int) -> bytes:
    b = bytearray(data)
    b[4 * index : 4 * index + 4] = struct.pack(">i", value)
    return fix_check(bytes(b))


def code_of(exc: pytest.ExceptionInfo) -> P.ErrorCode:
    return exc.value.code


# --- layouts ----------------------------------------------------------------------


def test_sizes_and_golden_bytes():
    assert (P.HEADER_SIZE, P.COMMAND_SIZE, P.STATUS_SIZE) == (16, 64, 96)
    data = P.encode_command(P.Command(P.CommandType.HELLO, 1, arg0=500, arg1=1))
    assert (
        data.hex()
        == (
            "4450434d"
            "0001"
            "0001"
            "0040"
            "0000"
            "00000001"  # magic, version, type, length, flags, seq
            "000001f4"
            "00000001"  # arg0 = 500 ms, arg1 = version 1
            + "00000000" * 6
            + "00" * 12  # values, text
            + f"{P.check_word(data[:-4]):08x}"
        )
    )
    off = P.encode_command(offset(values=(1.0, -1.0, 0, 0, 0, 0.0001)))
    assert off[24:36] == struct.pack(">iii", 10000, -10000, 0) and off[44:48] == struct.pack(
        ">i", 1
    )


def test_field_tables_cover_the_packets_and_match_the_readme():
    text = README.read_text(encoding="utf-8")
    for fields, size in ((P.COMMAND_FIELDS, P.COMMAND_SIZE), (P.STATUS_FIELDS, P.STATUS_SIZE)):
        pos = 0
        for off, length, name, _ in fields:
            assert off == pos, name
            pos += length
            assert re.search(rf"\|\s*{off}\s*\|\s*{length}\s*\|\s*`{name}`\s*\|", text), (
                f"README lacks {off} {length} {name}"
            )
        assert pos == size
    for ctype in P.CommandType:
        assert re.search(rf"\|\s*{int(ctype)}\s*\|\s*`{ctype.name}`", text), ctype
    for code in P.ErrorCode:
        assert re.search(rf"\|\s*{int(code)}\s*\|\s*`{code.name}`", text), code


def test_check_word_is_the_xor_of_the_words():
    data = P.encode_command(offset())
    words = struct.unpack(">16I", data)
    acc = 0
    for w in words[:-1]:
        acc ^= w
    assert words[-1] == acc


# --- round trips ---------------------------------------------------------------------


def test_command_round_trip_quantises_to_1e4():
    cmd = P.Command(
        P.CommandType.JOG,
        42,
        flags=0,
        arg0=2,
        arg1=1,
        values=(5.00004, 0.0, 0.0, 0, 0, 0),
        text="cube/H1",
    )
    back = P.decode_command(P.encode_command(cmd))
    assert (
        back.type == P.CommandType.JOG
        and back.seq == 42
        and back.arg0 == 2
        and back.text == "cube/H1"
    )
    assert back.values[0] == pytest.approx(5.0, abs=1e-12)


def test_status_round_trip_and_unknown_pose():
    st0 = status(facility="DPMO", code=5, state=int(P.State.ALARM))
    back = P.decode_status(P.encode_status(st0))
    assert back.alarm == "DPMO-005" and back.has(P.State.ALARM) and back.pose == st0.pose
    assert back.do(1) and back.di(2) and not back.do(2)
    unknown = P.decode_status(P.encode_status(status(pose=None)))
    assert unknown.pose is None


def test_pending_rounds_away_from_zero():
    back = P.decode_status(P.encode_status(status(pending=(3e-9, -3e-9, 0.0, 0.00011, 0.0, 0.0))))
    assert back.pending[:4] == (0.0001, -0.0001, 0.0, 0.0002)


# --- encoders refuse what cannot be sent ------------------------------------------------


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_encoder_refuses_non_finite(bad):
    with pytest.raises(P.ProtocolError, match="not a finite number") as exc:
        P.encode_command(offset(values=(0.1, bad, 0, 0, 0, 0)))
    assert code_of(exc) == P.ErrorCode.NOT_A_NUMBER
    assert isinstance(exc.value, DeviceError)


def test_encoder_refuses_out_of_range_and_bad_fields():
    with pytest.raises(P.ProtocolError, match="beyond"):
        P.encode_command(offset(values=(3e5, 0, 0, 0, 0, 0)))
    with pytest.raises(P.ProtocolError, match="ASCII"):
        P.encode_command(P.Command(P.CommandType.JOG, 1, text="cube/H1-too-long"))
    with pytest.raises(P.ProtocolError, match="flags"):
        P.encode_command(P.Command(P.CommandType.STOP_TRACKING, 1, flags=8))


# --- decoders reject bad input with a clear reason -----------------------------------------


@pytest.mark.parametrize(
    ("mutate", "code", "message"),
    [
        (lambda d: d[:40], P.ErrorCode.LENGTH, "short packet: 40 of 64 bytes"),
        (lambda d: d + b"\0" * 8, P.ErrorCode.LENGTH, "oversized packet: 72 bytes"),
        (lambda d: b"XPCM" + d[4:], P.ErrorCode.BAD_MAGIC, "bad magic"),
        (lambda d: reframe(d, version=2), P.ErrorCode.VERSION, "peer speaks protocol version 2"),
        (lambda d: reframe(d, length=200), P.ErrorCode.LENGTH, "oversized packet: declares 200"),
        (lambda d: reframe(d, length=48), P.ErrorCode.LENGTH, "short packet: declares 48"),
        (lambda d: d[:30] + bytes([d[30] ^ 1]) + d[31:], P.ErrorCode.CHECKSUM, "check word"),
        (lambda d: reframe(d, type=99), P.ErrorCode.UNKNOWN_TYPE, "unknown command type 99"),
        (lambda d: reframe(d, flags=0x10), P.ErrorCode.BAD_FIELD, "unknown flags"),
        (lambda d: set_word(d, 7, P.NAN_WORD), P.ErrorCode.NOT_A_NUMBER, "value 2 is not a number"),
        (lambda d: fix_check(d[:50] + b"\x01" + d[51:]), P.ErrorCode.BAD_FIELD, "text field"),
    ],
)
def test_command_decoder_rejections(mutate, code, message):
    with pytest.raises(P.ProtocolError, match=re.escape(message)) as exc:
        P.decode_command(mutate(P.encode_command(offset())))
    assert code_of(exc) == code
    assert f"DPC-{int(code):03d}" in str(exc.value)


@pytest.mark.parametrize(
    ("mutate", "code", "message"),
    [
        (lambda d: d[:95], P.ErrorCode.LENGTH, "short packet"),
        (lambda d: reframe(d, version=0), P.ErrorCode.VERSION, "version 0"),
        (lambda d: reframe(d, type=0x42), P.ErrorCode.UNKNOWN_TYPE, "unknown status type"),
        (lambda d: reframe(d, flags=7), P.ErrorCode.BAD_FIELD, "pose kind"),
        (lambda d: set_word(d, 5, 0x4000), P.ErrorCode.BAD_FIELD, "state bits"),
        (lambda d: set_word(d, 8, P.NAN_WORD), P.ErrorCode.NOT_A_NUMBER, "partly not a number"),
        (lambda d: set_word(d, 14, P.NAN_WORD), P.ErrorCode.NOT_A_NUMBER, "pending offset"),
        (
            lambda d: set_word(d, 19, int.from_bytes(b"DPC\0", "big")),
            P.ErrorCode.BAD_FIELD,
            "facility set",
        ),
        (
            lambda d: set_word(d, 19, int.from_bytes(b"dp\0\0", "big")),
            P.ErrorCode.BAD_FIELD,
            "upper-case",
        ),
        (lambda d: set_word(d, 22, 1), P.ErrorCode.BAD_FIELD, "reserved"),
    ],
)
def test_status_decoder_rejections(mutate, code, message):
    with pytest.raises(P.ProtocolError, match=re.escape(message)) as exc:
        P.decode_status(mutate(P.encode_status(status())))
    assert code_of(exc) == code


def test_read_packet_checks_the_header_before_waiting_for_the_rest():
    data = reframe(P.encode_command(offset()), version=3)
    calls = []

    def recv_exact(n: int) -> bytes:
        calls.append(n)
        return data[:n]

    with pytest.raises(P.ProtocolError, match="version 3"):
        P.read_packet(recv_exact, P.COMMAND_MAGIC, P.COMMAND_SIZE)
    assert calls == [16]


def test_fatal_codes():
    for code in (
        P.ErrorCode.BAD_MAGIC,
        P.ErrorCode.VERSION,
        P.ErrorCode.CHECKSUM,
        P.ErrorCode.SEQUENCE,
    ):
        assert code in P.FATAL_CODES
    assert P.ErrorCode.LIMIT not in P.FATAL_CODES
    assert "zero-distance" in P.describe("DPMO", 5)
    assert "beyond" in P.describe("DPC", int(P.ErrorCode.LIMIT))


# --- fuzzing ---------------------------------------------------------------------------------


def _valid_or_protocol_error(decode, data: bytes, encode) -> None:
    try:
        pkt = decode(data)
    except P.ProtocolError as exc:
        assert exc.code in P.ErrorCode
        assert str(exc).startswith("protocol: ")
        return
    assert encode(pkt) == data  # anything accepted is exactly a packet this side could send


@FUZZ
@given(st.binary(max_size=160))
def test_fuzz_command_decoder_random_bytes(data):
    _valid_or_protocol_error(P.decode_command, data, P.encode_command)


@FUZZ
@given(st.binary(max_size=160))
def test_fuzz_status_decoder_random_bytes(data):
    _valid_or_protocol_error(P.decode_status, data, P.encode_status)


@FUZZ
@given(st.integers(0, 63), st.integers(1, 255), st.booleans())
def test_fuzz_command_decoder_mutations(index, xor, fix):
    data = bytearray(P.encode_command(offset()))
    data[index] ^= xor
    raw = fix_check(bytes(data)) if fix and index < 60 else bytes(data)
    try:
        pkt = P.decode_command(raw)
    except P.ProtocolError:
        return
    assert fix and index < 60  # a corrupted packet never passes its check word
    assert P.encode_command(pkt) == raw


words = st.integers(-(2**31), 2**31 - 1)


@FUZZ
@given(
    st.lists(words, min_size=24, max_size=24),
    st.sampled_from(list(P.StatusType)),
    st.integers(0, 3),
)
def test_fuzz_status_decoder_structured(ws, stype, kind):
    """Well-framed statuses with arbitrary payload words."""
    ws[0] = int.from_bytes(P.STATUS_MAGIC, "big", signed=True)
    ws[1] = (P.VERSION << 16) | int(stype)
    ws[2] = (P.STATUS_SIZE << 16) | kind
    body = struct.pack(">24i", *ws)[:-4]
    data = body + P.check_word(body).to_bytes(4, "big")
    _valid_or_protocol_error(P.decode_status, data, P.encode_status)


@FUZZ
@given(st.lists(words, min_size=16, max_size=16), st.sampled_from(list(P.CommandType)))
def test_fuzz_command_decoder_structured(ws, ctype):
    ws[0] = int.from_bytes(P.COMMAND_MAGIC, "big", signed=True)
    ws[1] = (P.VERSION << 16) | int(ctype)
    ws[2] = (P.COMMAND_SIZE << 16) | (ws[2] & 3)
    body = struct.pack(">16i", *ws)[:-4]
    data = body + P.check_word(body).to_bytes(4, "big")
    _valid_or_protocol_error(P.decode_command, data, P.encode_command)


@FUZZ
@given(
    st.lists(st.floats(-1e4, 1e4, allow_nan=False), min_size=6, max_size=6),
    st.integers(1, 2**32 - 1),
)
def test_fuzz_command_round_trip(values, seq):
    cmd = P.Command(P.CommandType.OFFSET, seq, values=tuple(values))
    back = P.decode_command(P.encode_command(cmd))
    assert back.seq == seq
    assert all(abs(a - b) <= 0.5e-4 + 1e-9 for a, b in zip(values, back.values, strict=True))
