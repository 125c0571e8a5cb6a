"""The DTrack ASCII wire format: the manual's example, the column-wise matrix, round
trips, and what the parser does with input that is not a pose."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from dpc_udp_tracker.dtrack import (
    Limits,
    MalformedDatagram,
    angles_from_matrix,
    encode_datagram,
    matrix_from_angles,
    parse_datagram,
)

# The example line of the ART DTrack2 user manual, appendix "Output of measurement
# data via Ethernet", section "Standard 6DOF bodies" (one body, id 0).
MANUAL_6D = (
    "6d 1 [0 1.000][326.848 -187.216 109.503 -160.4704 -3.6963 -7.0913]"
    "[-0.940508 -0.339238 -0.019025 0.333599 -0.932599 0.137735 -0.064467 0.123194 0.990286]"
)
MANUAL = f"fr 21753\r\nts 39596.024831\r\n6dcal 2\r\n{MANUAL_6D}\r\n".encode()

IDENTITY = "[1 0 0 0 1 0 0 0 1]"


def body(body_id: int = 0, q: str = "1.000", loc: str = "1 2 3 0 0 0", mat: str = IDENTITY) -> str:
    return f"[{body_id} {q}][{loc}]{mat}"


def six_d(*bodies: str) -> bytes:
    return f"fr 1\r\n6d {len(bodies)} {''.join(bodies)}\r\n".encode()


def is_rotation(R: np.ndarray, tol: float = 1e-9) -> bool:
    return bool(
        np.all(np.isfinite(R))
        and np.max(np.abs(R.T @ R - np.eye(3))) < tol
        and np.linalg.det(R) > 0
    )


# -- the manual's example -----------------------------------------------------------------


def test_manual_example_parses_to_its_pose() -> None:
    dg = parse_datagram(MANUAL)
    assert (dg.frame, dg.timestamp_s, dg.calibrated, dg.has_6d) == (21753, 39596.024831, 2, True)
    b = dg.bodies[0]
    assert b.valid and b.quality == 1.0
    assert b.position_mm == (326.848, -187.216, 109.503)
    # column-wise: b0 b1 b2 is the first column
    wire = np.array([[-0.940508, 0.333599, -0.064467],
                     [-0.339238, -0.932599, 0.123194],
                     [-0.019025, 0.137735, 0.990286]])  # fmt: skip
    assert np.max(np.abs(b.rotation - wire)) < 2e-6
    assert is_rotation(b.rotation)
    T = b.pose()
    assert T.shape == (4, 4) and np.allclose(T[3], [0, 0, 0, 1])
    assert np.allclose(T[:3, 3], [326.848, -187.216, 109.503])


def test_manual_angles_agree_with_the_column_wise_matrix() -> None:
    """The manual's η θ φ give its matrix read column-wise (R = Rx(φ)·Ry(θ)·Rz(η)),
    and not the transpose: the layout and the convention are confirmed together."""
    R = parse_datagram(MANUAL).bodies[0].rotation
    from_angles = matrix_from_angles(-160.4704, -3.6963, -7.0913)
    assert np.max(np.abs(from_angles - R)) < 1e-5
    assert np.max(np.abs(from_angles - R.T)) > 0.1
    assert np.allclose(angles_from_matrix(R), (-160.4704, -3.6963, -7.0913), atol=1e-3)


def test_a_quarter_turn_about_z_is_read_column_wise() -> None:
    # the body's x axis points along the room's y axis: first column (0, 1, 0)
    dg = parse_datagram(six_d(body(mat="[0 1 0 -1 0 0 0 0 1]")))
    R = dg.bodies[0].rotation
    assert np.allclose(R @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(R @ [0, 1, 0], [-1, 0, 0])


# -- round trips ----------------------------------------------------------------------------

unit = st.floats(-1.0, 1.0, allow_nan=False)
quaternions = st.tuples(unit, unit, unit, unit).filter(lambda q: sum(v * v for v in q) > 0.01)


def quat_matrix(q: tuple[float, float, float, float]) -> np.ndarray:
    w, x, y, z = np.asarray(q) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@settings(max_examples=150, deadline=None)
@given(
    q=quaternions,
    pos=st.tuples(*[st.floats(-5000.0, 5000.0, allow_nan=False)] * 3),
    body_id=st.integers(0, 99),
    frame=st.integers(0, 2**32 - 1),
    ts=st.floats(0.0, 86399.999999, allow_nan=False),
)
def test_encode_then_parse_gives_the_pose_back(q, pos, body_id, frame, ts) -> None:
    T = np.eye(4)
    T[:3, :3] = quat_matrix(q)
    T[:3, 3] = pos
    dg = parse_datagram(
        encode_datagram(frame=frame, timestamp_s=ts, bodies=[(body_id, 1.0, T)], calibrated=100)
    )
    assert dg.frame == frame and abs(dg.timestamp_s - ts) < 1e-6 and dg.calibrated == 100
    got = dg.bodies[body_id].pose()
    assert np.max(np.abs(got[:3, 3] - T[:3, 3])) <= 0.0005 + 1e-9  # printed to 0.001 mm
    assert np.max(np.abs(got[:3, :3] - T[:3, :3])) < 2e-6  # printed to 1e-6
    assert is_rotation(got[:3, :3])


@settings(max_examples=300, deadline=None)
@given(q=quaternions)
@example(q=(5.960464477539063e-08, 0.75, 0.0, 0.75))  # θ within 1e-7 rad of 90°
@example(q=(0.0, 1.0, 0.0, 1.0))  # θ = 90° exactly
@example(q=(1.0, 0.0, 0.0, 0.0))
def test_angles_round_trip(q) -> None:
    R = quat_matrix(q)
    assert np.max(np.abs(matrix_from_angles(*angles_from_matrix(R)) - R)) < 1e-9


def test_angles_in_gimbal_lock() -> None:
    R = matrix_from_angles(30.0, 90.0, 0.0)
    assert np.max(np.abs(matrix_from_angles(*angles_from_matrix(R)) - R)) < 1e-9


# -- the grammar --------------------------------------------------------------------------


@pytest.mark.parametrize("sep", ["\r\n", "\n", "\r", "\n\r\n"])
def test_line_separators(sep: str) -> None:
    dg = parse_datagram(MANUAL.decode().replace("\r\n", sep).encode() + b"\0")
    assert dg.frame == 21753 and dg.bodies[0].valid


def test_other_identifiers_are_ignored() -> None:
    text = (
        "fr 7\r\n3d 1 [0 1.000][1.0 2.0 3.0]\r\n"
        "6df2 1 1 [0 1.000 8 2][1 2 3][1 0 0 0 1 0 0 0 1][0 0.0 0.0]\r\n"
        f"{MANUAL_6D}\r\ngl 0\r\n"
    )
    dg = parse_datagram(text.encode())
    assert dg.ignored == ("3d", "6df2", "gl") and dg.bodies[0].valid


def test_no_6d_line_and_an_empty_6d_line() -> None:
    assert not parse_datagram(b"fr 3\r\nts 1.5\r\n").has_6d
    dg = parse_datagram(b"fr 3\r\n6d 0\r\n")
    assert dg.has_6d and dg.bodies == {}


MALFORMED = [
    (b"", "empty"),
    ("fr 1\r\n6d 0 é\r\n".encode(), "not ASCII"),
    (b"hello world", "no fr, ts, 6dcal or 6d line"),
    (b"#garbage {\n", "does not start with a DTrack identifier"),
    (b"FR 12\r\n", "does not start with a DTrack identifier"),
    (b"\x00\xff\xfe", "not ASCII"),
    (b"fr x\r\n", "frame counter 'x' is not an unsigned integer"),
    (b"fr -1\r\n", "frame counter"),
    (b"fr 1 2\r\n", "frame counter"),
    (b"fr\r\n", "frame counter"),
    (b"fr 1\r\nfr 2\r\n", "a second 'fr' line"),
    (b"ts abc\r\n", "timestamp 'abc' is not a number"),
    (b"ts -1.0\r\n", "not a time"),
    (b"ts nan\r\n", "not a time"),
    (b"ts 1_0\r\n", "not a number"),
    (b"6dcal two\r\n", "number of calibrated bodies"),
    (six_d(body(), body(1)).replace(b"6d 2", b"6d 3"), "3 bodies announced but 6 blocks"),
    (six_d(body(loc="1 2 3")), "has 3 values, expected 6"),
    (six_d(body(mat="[1 0 0 0 1 0 0 0]")), "has 8 values, expected 9"),
    (six_d("[0][1 2 3 0 0 0]" + IDENTITY), "block [id qu] has 1 values, expected 2"),
    (six_d(body(body_id="x")), "body id 'x' is not an unsigned integer"),  # type: ignore[arg-type]
    (six_d(body(body_id=-1)), "body id '-1'"),
    (six_d(body(q="good")), "quality 'good' is not a number"),
    (six_d(body(loc="1 2 3 0 0 zero")), "is not a number"),
    (six_d(body(loc="1_000 2 3 0 0 0")), "is not a number"),
    (b"6d 1 [0 1.000] junk [1 2 3 0 0 0]" + IDENTITY.encode(), "'junk' outside a [...] block"),
    (six_d(body())[:-2] + b" tail\r\n", "'tail' outside a [...] block"),
    (b"6d 1 [0 [1.000][1 2 3 0 0 0]" + IDENTITY.encode(), "outside a [...] block"),
    (b"6d 1 [0 1.000][1 2 3 0 0 0][1 0 0 0 1 0 0 0 1\r\n", "outside a [...] block"),
    (b"6d one\r\n", "number of bodies 'one'"),
    (six_d(body()) + six_d(body()), "a second 'fr' line"),
    (b"6d 0\r\n6d 0\r\n", "a second '6d' line"),
]


@pytest.mark.parametrize(("data", "reason"), MALFORMED)
def test_malformed_datagrams_are_refused_with_a_reason(data: bytes, reason: str) -> None:
    with pytest.raises(MalformedDatagram) as info:
        parse_datagram(data)
    assert reason in info.value.reason


def test_the_reason_names_the_line() -> None:
    with pytest.raises(MalformedDatagram, match=r"line 3 \('6d'\)"):
        parse_datagram(b"fr 1\r\nts 2.0\r\n6d 1 [0 1.000]\r\n")


# -- bodies that are not poses ----------------------------------------------------------------

BAD_BODIES = [
    (body(loc="nan 2 3 0 0 0"), "NaN or infinite value"),
    (body(loc="1 2 3 nan 0 0"), "NaN or infinite value"),  # even an unused angle
    (body(mat="[1 0 0 0 inf 0 0 0 1]"), "NaN or infinite value"),
    (body(mat="[-nan 0 0 0 1 0 0 0 1]"), "NaN or infinite value"),
    (body(q="nan"), "quality is NaN"),
    (body(mat="[1.1 0 0 0 1.1 0 0 0 1.1]"), "not orthonormal"),
    (body(mat="[1 0.01 0 0 1 0 0 0 1]"), "not orthonormal"),
    (body(mat="[0 0 0 0 0 0 0 0 0]"), "not orthonormal"),
    (body(mat="[1 0 0 0 1 0 0 0 -1]"), "reflection"),
    (body(loc="25000 0 0 0 0 0"), "max_range_mm"),
]


@pytest.mark.parametrize(("text", "problem"), BAD_BODIES)
def test_a_body_that_is_no_pose_has_a_problem_and_no_pose(text: str, problem: str) -> None:
    dg = parse_datagram(six_d(text, body(1)))
    b = dg.bodies[0]
    assert not b.valid and problem in b.problem and b.rotation is None
    with pytest.raises(ValueError, match="has no pose"):
        b.pose()
    assert dg.bodies[1].valid  # the other body of the line is unaffected


def test_an_id_given_twice_makes_both_entries_unusable() -> None:
    dg = parse_datagram(six_d(body(3), body(3), body(4)))
    assert "appears twice" in dg.bodies[3].problem
    assert dg.bodies[4].valid


def test_print_rounding_is_removed_from_accepted_rotations() -> None:
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(50):
        R = quat_matrix(tuple(rng.normal(size=4)))
        noisy = R + rng.uniform(-2.5e-4, 2.5e-4, (3, 3))  # |RᵀR − I| up to ~1e-3
        if np.max(np.abs(noisy.T @ noisy - np.eye(3))) > 1e-3:
            continue
        mat = "[" + " ".join(f"{v:.9f}" for v in noisy.T.reshape(9)) + "]"
        got = parse_datagram(six_d(body(mat=mat))).bodies[0].rotation
        U, _, Vt = np.linalg.svd(noisy)
        assert is_rotation(got, 1e-9) and np.max(np.abs(got - U @ Vt)) < 1e-9
        checked += 1
    assert checked >= 20


def test_limits_are_configurable() -> None:
    data = six_d(body(loc="1500 0 0 0 0 0", mat="[1 0.002 0 0 1 0 0 0 1]"))
    assert parse_datagram(data).bodies[0].problem is not None  # 2e-3 > default 1e-3
    lenient = parse_datagram(data, Limits(max_range_mm=2000.0, orthonormal_tol=5e-3))
    assert lenient.bodies[0].valid and is_rotation(lenient.bodies[0].rotation)
    strict = parse_datagram(data, Limits(max_range_mm=1000.0, orthonormal_tol=5e-3))
    assert "max_range_mm" in strict.bodies[0].problem


# -- never a pose from garbage ------------------------------------------------------------------


def check_invariant(data: bytes) -> None:
    """Either a MalformedDatagram, or every body is a proper pose or has a problem."""
    try:
        dg = parse_datagram(data)
    except MalformedDatagram as exc:
        assert exc.reason
        return
    for b in dg.bodies.values():
        if b.valid:
            T = b.pose()
            assert is_rotation(T[:3, :3], 1e-9) and np.all(np.isfinite(T))
            assert max(abs(v) for v in b.position_mm) <= 20000.0
            assert math.isfinite(b.quality)
        else:
            assert b.problem and b.rotation is None


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400))
def test_random_bytes_never_give_a_bad_pose(data: bytes) -> None:
    check_invariant(data)


DTRACKISH = st.text(alphabet="0123456789 .-+e[]\r\nfrts6dcalinf", max_size=300)


@settings(max_examples=300, deadline=None)
@given(DTRACKISH)
def test_dtrack_like_text_never_gives_a_bad_pose(text: str) -> None:
    check_invariant(text.encode())


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_mutated_datagrams_never_give_a_bad_pose(data) -> None:
    raw = bytearray(MANUAL + six_d(body(1))[6:])
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(raw) - 1))
        op = data.draw(st.sampled_from(["replace", "delete", "insert"]))
        byte = data.draw(st.sampled_from(list(b"0123456789.-[] \r\nnaifx")))
        if op == "replace":
            raw[i] = byte
        elif op == "delete":
            del raw[i]
        else:
            raw.insert(i, byte)
    check_invariant(bytes(raw))


def test_parse_time_per_datagram() -> None:
    """Two bodies, as a recipe streams them; a regression guard with a wide margin
    (measured ≈ 0.1 ms on a 2-core container)."""
    T = np.eye(4)
    T[:3, 3] = (100.0, -200.0, 2500.0)
    data = encode_datagram(frame=1, timestamp_s=1.0, bodies=[(0, 1.0, T), (1, 1.0, T)])
    parse_datagram(data)
    n = 500
    t0 = time.perf_counter()
    for _ in range(n):
        parse_datagram(data)
    per = (time.perf_counter() - t0) / n
    assert per < 2e-3, f"{per * 1e6:.0f} µs per datagram"
