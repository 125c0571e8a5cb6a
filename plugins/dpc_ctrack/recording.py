"""Recordings: writing (``dpc record``, the ``record:`` option), reading dpc's own
JSONL recordings and other programs' CSV exports (through a :class:`ColumnMapping`),
and replaying them as a frame source.

A recording is the stream itself: a header line — a ``hello`` with
``"format": "dpc-ctrack-recording"``, the models, units and rate — then one
``frame`` line per frame (each may carry ``rx``, the time dpc received it), and
optionally an ``end`` line with the stream statistics. A raw capture of a bridge
(its ``hello`` and frames) is therefore a valid recording too.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np

from dpc.clock import Clock
from dpc.errors import ConfigError

from .config import ColumnMapping
from .protocol import (
    DEFAULT_LIMITS,
    PROTOCOL,
    RECORDING_FORMAT,
    UNITS,
    Frame,
    Hello,
    Limits,
    ModelSample,
    Other,
    ProtocolError,
    model_dict,
    parse_frame,
    parse_line,
)


class RecordingError(ConfigError):
    """A recording (or an export and its column mapping) cannot be read."""


# -- writing ----------------------------------------------------------------------------


class RecordingWriter:
    """Writes a recording as frames come (flushed every second, so an interrupted
    recording keeps what it got). The header is written with the first frame so
    that it can list the models actually seen."""

    def __init__(
        self,
        path: str | Path,
        *,
        rate_hz: float | None,
        models: Iterable[str] = (),
        source: str = "",
        frame: str = "sensor",
        extra: dict[str, Any] | None = None,
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = self.path.open("w", encoding="utf-8")
        self.rate_hz = rate_hz
        self.models = list(models)
        self.source = source
        self.frame = frame
        self.extra = dict(extra or {})
        self.frames = 0
        self._header_written = False
        self._last_flush = time.monotonic()
        self._t_first: float | None = None
        self._t_last: float | None = None

    def _header(self, first: Frame | None) -> None:
        models = list(self.models)
        if first is not None:
            models += [n for n in first.models if n not in models]
        obj: dict[str, Any] = {
            "type": "hello",
            "protocol": PROTOCOL,
            "format": RECORDING_FORMAT,
            "version": 1,
            "rate_hz": self.rate_hz,
            "models": models,
            "units": UNITS,
            "frame": self.frame,
            "source": self.source,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        if self.rate_hz is None:
            del obj["rate_hz"]
        obj.update(self.extra)
        self._f.write(json.dumps(obj, separators=(",", ":"), ensure_ascii=False) + "\n")
        self._header_written = True

    def write(self, frame: Frame) -> None:
        if not self._header_written:
            self._header(frame)
        obj: dict[str, Any] = {"type": "frame"}
        if frame.seq is not None:
            obj["seq"] = frame.seq
        obj["t"] = round(frame.t, 6)
        if frame.received is not None:
            obj["rx"] = round(frame.received, 6)
        obj["models"] = [model_dict(m) for m in frame.models.values()]
        self._f.write(json.dumps(obj, separators=(",", ":"), ensure_ascii=False) + "\n")
        self.frames += 1
        if self._t_first is None:
            self._t_first = frame.t
        self._t_last = frame.t
        now = time.monotonic()
        if now - self._last_flush > 1.0:
            self._f.flush()
            self._last_flush = now

    def close(self, stats: dict[str, Any] | None = None) -> None:
        if self._f.closed:
            return
        if not self._header_written:
            self._header(None)
        end: dict[str, Any] = {"type": "end", "frames": self.frames}
        if self._t_first is not None and self._t_last is not None:
            end["duration_s"] = round(self._t_last - self._t_first, 6)
            if self.frames > 1 and self._t_last > self._t_first:
                end["rate_hz"] = round((self.frames - 1) / (self._t_last - self._t_first), 4)
        if stats:
            end["stats"] = stats
        self._f.write(json.dumps(end, separators=(",", ":"), default=str) + "\n")
        self._f.close()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# -- reading ----------------------------------------------------------------------------


@dataclass
class Recording:
    """A loaded recording: its header and frames (device times increasing)."""

    path: Path
    header: Hello
    frames: list[Frame]
    end: dict[str, Any] | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def models(self) -> list[str]:
        names = list(self.header.models)
        for f in self.frames:
            names += [n for n in f.models if n not in names]
        return names

    @property
    def rate_hz(self) -> float | None:
        """The header's rate, else the rate the frame times show."""
        if self.header.rate_hz:
            return self.header.rate_hz
        return self.measured_rate_hz

    @property
    def measured_rate_hz(self) -> float | None:
        if len(self.frames) < 2:
            return None
        span = self.frames[-1].t - self.frames[0].t
        return (len(self.frames) - 1) / span if span > 0 else None

    @property
    def duration_s(self) -> float:
        return self.frames[-1].t - self.frames[0].t if self.frames else 0.0


def load_recording(
    path: str | Path, columns: ColumnMapping | None = None, limits: Limits = DEFAULT_LIMITS
) -> Recording:
    """Load a dpc recording (JSONL), or a CSV export read through ``columns``.
    Raises :class:`RecordingError` naming the file and line of any defect."""
    p = Path(path)
    if not p.is_file():
        raise RecordingError(
            f"{p}: no such recording",
            hint="record one with `dpc record --tracker ctrack --out FILE`",
        )
    if columns is not None:
        return import_csv(p, columns, limits)
    with p.open("rb") as f:
        head = f.read(1)
    if head not in (b"{", b""):
        raise RecordingError(
            f"{p}:1: not a dpc-ctrack recording (it does not start with a JSON header line)",
            hint="to read another program's CSV export, give a column mapping (replay.columns, or --columns MAP.yaml)",
        )
    return _load_jsonl(p, limits)


def _load_jsonl(p: Path, limits: Limits) -> Recording:
    header: Hello | None = None
    frames: list[Frame] = []
    end: dict[str, Any] | None = None
    last_t = -math.inf
    with p.open("r", encoding="utf-8", errors="strict") as f:
        try:
            lines = list(f)
        except UnicodeDecodeError as exc:
            raise RecordingError(f"{p}: not UTF-8 text ({exc.reason})") from None
    for no, line in enumerate(lines, 1):
        text = line.strip()
        if not text:
            continue
        try:
            msg = parse_line(text, limits)
        except ProtocolError as exc:
            if header is None:
                raise RecordingError(
                    f"{p}:{no}: bad header: {exc}",
                    hint=f'the first line must be {{"type": "hello", "protocol": "{PROTOCOL}", "models": [...], ...}}',
                ) from None
            raise RecordingError(f"{p}:{no}: {exc}") from None
        if header is None:
            if not isinstance(msg, Hello):
                raise RecordingError(
                    f"{p}:{no}: bad header: expected a 'hello' line with the models, units and rate, "
                    f"got a {'frame' if isinstance(msg, Frame) else repr(getattr(msg, 'type', '?'))} line",
                    hint=f'the first line must be {{"type": "hello", "protocol": "{PROTOCOL}", "models": [...], ...}}',
                )
            _check_header(p, no, msg)
            header = msg
            continue
        if isinstance(msg, Frame):
            if msg.t <= last_t:
                raise RecordingError(
                    f"{p}:{no}: frame time {msg.t} does not increase (previous {last_t})"
                )
            last_t = msg.t
            frames.append(msg)
        elif isinstance(msg, Other) and msg.type == "end":
            end = msg.info
        elif isinstance(msg, Hello):
            raise RecordingError(f"{p}:{no}: a second header line (two recordings concatenated?)")
    if header is None:
        raise RecordingError(f"{p}: empty recording (no header line)")
    if not frames:
        raise RecordingError(f"{p}: the recording has a header but no frames")
    return Recording(p, header, frames, end)


def _check_header(p: Path, no: int, hello: Hello) -> None:
    fmt = hello.info.get("format")
    if fmt is not None and fmt != RECORDING_FORMAT:
        raise RecordingError(f"{p}:{no}: bad header: format {fmt!r}, expected {RECORDING_FORMAT!r}")
    version = hello.info.get("version", 1)
    if fmt is not None and version != 1:
        raise RecordingError(
            f"{p}:{no}: bad header: recording version {version!r}; this dpc reads version 1"
        )
    units = hello.info.get("units")
    if units is not None:
        if not isinstance(units, dict):
            raise RecordingError(f"{p}:{no}: bad header: 'units' must be an object")
        if units.get("position", "mm") != "mm":
            raise RecordingError(
                f"{p}:{no}: bad header: position unit {units.get('position')!r}; dpc recordings are in mm",
                hint="import other units through a column mapping (position_unit)",
            )


# -- CSV import -------------------------------------------------------------------------

_TIME_SCALE = {"s": 1.0, "ms": 1e-3, "us": 1e-6}
_POS_SCALE = {"mm": 1.0, "m": 1000.0, "in": 25.4}


def import_csv(p: Path, m: ColumnMapping, limits: Limits = DEFAULT_LIMITS) -> Recording:
    """Read a CSV export through a column mapping into a :class:`Recording`."""
    with p.open("r", encoding="utf-8-sig", newline="") as f:
        reader = csv.DictReader(f, delimiter=m.delimiter)
        columns = reader.fieldnames or []
        rows = list(reader)
    if not columns:
        raise RecordingError(f"{p}: empty CSV file")
    names = [m.rename.get(n, n) for n in m.models] if m.layout == "wide" else []
    needed = _needed_columns(m)
    templates = [c for c in needed if "{model}" in c]
    if m.layout == "wide":
        wanted = [c for c in needed if "{model}" not in c] + [
            t.replace("{model}", n) for t in templates for n in m.models
        ]
    else:
        if templates:
            raise RecordingError(f"{p}: '{{model}}' in column names needs layout 'wide'")
        wanted = needed
    missing = [c for c in wanted if c not in columns]
    if missing:
        raise RecordingError(
            f"{p}:1: column(s) {', '.join(repr(c) for c in missing)} not found",
            hint=f"the file has the columns {', '.join(repr(c) for c in columns)}",
        )
    frames: list[Frame] = []
    current: dict[str, Any] | None = None
    last_t = -math.inf
    for no, row in enumerate(rows, 2):
        t = _number(row[m.time], p, no, m.time) * _TIME_SCALE[m.time_unit]
        if m.layout == "wide":
            items = [
                _row_model(row, m, src, dst, p, no)
                for src, dst in zip(m.models, names, strict=True)
            ]
            frames.append(_frame(t, items, p, no, limits, last_t))
            last_t = t
            continue
        name = (row[m.model] or "").strip()  # type: ignore[index]
        if not name:
            raise RecordingError(f"{p}:{no}: empty model name in column {m.model!r}")
        item = _row_model(row, m, None, m.rename.get(name, name), p, no)
        if current is not None and t == current["t"]:
            current["models"].append(item)
            continue
        if current is not None:
            frames.append(
                _frame(current["t"], current["models"], p, current["line"], limits, last_t)
            )
            last_t = current["t"]
        current = {"t": t, "models": [item], "line": no}
    if current is not None:
        frames.append(_frame(current["t"], current["models"], p, current["line"], limits, last_t))
    if not frames:
        raise RecordingError(f"{p}: no data rows")
    seen: list[str] = []
    for f in frames:
        seen += [n for n in f.models if n not in seen]
    header = Hello(
        PROTOCOL,
        m.rate_hz,
        seen,
        {"format": RECORDING_FORMAT, "source": f"import of {p.name}", "units": UNITS},
    )
    rec = Recording(p, header, frames)
    if header.rate_hz is None:
        header.rate_hz = _median_rate(frames)
    return rec


def _needed_columns(m: ColumnMapping) -> list[str]:
    cols = [m.time, m.x, m.y, m.z]
    cols += [m.qw, m.qx, m.qy, m.qz] if m.orientation == "quat" else [m.w, m.p, m.r]  # type: ignore[list-item]
    cols += [c for c in (m.visible, m.targets, m.residual) if c]
    if m.layout == "long":
        cols.append(m.model)  # type: ignore[arg-type]
    return [c for c in cols if c is not None]


def _number(text: str | None, p: Path, no: int, col: str) -> float:
    try:
        return float((text or "").strip())
    except ValueError:
        raise RecordingError(f"{p}:{no}: column {col!r}: expected a number, got {text!r}") from None


def _row_model(
    row: dict[str, str], m: ColumnMapping, src: str | None, name: str, p: Path, no: int
) -> dict[str, Any]:
    def col(c: str) -> str:
        return c.replace("{model}", src) if src is not None else c

    def cell(c: str | None) -> str:
        return (row.get(col(c)) or "").strip() if c else ""

    item: dict[str, Any] = {"name": name}
    if m.visible:
        item["visible"] = cell(m.visible).lower() in {v.lower() for v in m.visible_values}
    if m.targets and cell(m.targets):
        try:
            item["targets"] = int(float(cell(m.targets)))
        except ValueError:
            item["targets"] = cell(m.targets)  # the frame check makes the model invisible
    if m.residual and cell(m.residual):
        item["residual"] = _float_or_nan(cell(m.residual))
    pos_cells = [cell(m.x), cell(m.y), cell(m.z)]
    ang_cols = [m.qw, m.qx, m.qy, m.qz] if m.orientation == "quat" else [m.w, m.p, m.r]
    ang_cells = [cell(c) for c in ang_cols]
    if not all(pos_cells + ang_cells):  # an empty cell: not measured
        if "visible" not in item or item["visible"]:
            item["visible"] = False
            item["problem"] = "empty cells"
        return item
    item.setdefault("visible", True)
    scale = _POS_SCALE[m.position_unit]
    item["pos"] = [_float_or_nan(c) * scale for c in pos_cells]
    angles = [_float_or_nan(c) for c in ang_cells]
    if m.orientation == "quat":
        item["quat"] = angles
    elif m.orientation == "wpr":
        item["wpr"] = [math.degrees(a) for a in angles] if m.angle_unit == "rad" else angles
    else:
        if not all(math.isfinite(a) for a in angles):
            item["wpr"] = angles  # invalid: the frame check makes the model invisible
        else:
            from scipy.spatial.transform import Rotation

            q = Rotation.from_euler(
                m.euler, angles, degrees=m.angle_unit == "deg"
            ).as_quat()  # x, y, z, w
            item["quat"] = [float(q[3]), float(q[0]), float(q[1]), float(q[2])]
    return item


def _float_or_nan(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return math.nan


def _frame(
    t: float, items: list[dict[str, Any]], p: Path, no: int, limits: Limits, last_t: float
) -> Frame:
    if not math.isfinite(t):
        raise RecordingError(f"{p}:{no}: non-finite time {t}")
    if t <= last_t:
        raise RecordingError(
            f"{p}:{no}: time {t} does not increase (previous frame {last_t}); sort the export by time"
        )
    try:
        return parse_frame({"t": t, "models": items}, limits)
    except ProtocolError as exc:
        raise RecordingError(f"{p}:{no}: {exc}") from None


def _median_rate(frames: list[Frame]) -> float | None:
    if len(frames) < 2:
        return None
    dts = sorted(b.t - a.t for a, b in pairwise(frames))
    mid = dts[len(dts) // 2]
    return 1.0 / mid if mid > 0 else None


# -- replay -----------------------------------------------------------------------------


class ReplaySource:
    """Plays a recording on a clock.

    ``timing="original"``: frame *i* becomes available at ``start + (t_i − t_0)/speed``
    on the clock (a simulated clock makes this instant); ``"fast"``: every poll returns
    the next frame at once, stamped with the clock's time. Frames are re-timed onto the
    clock (``t`` = the time they are delivered), so the tracker treats the clock as shared.
    """

    def __init__(
        self,
        recording: Recording,
        clock: Clock,
        *,
        timing: str = "original",
        speed: float = 1.0,
        loop: bool = False,
    ) -> None:
        self.recording = recording
        self.clock = clock
        self.timing = timing
        self.speed = speed
        self.loop = loop
        self.hello: Hello | None = recording.header
        self.fatal = None
        self._i = 0
        self._start = 0.0
        self._t0 = recording.frames[0].t
        self._last_t = -math.inf
        self.loops = 0

    @property
    def description(self) -> str:
        return f"replay of {self.recording.path}"

    @property
    def ended(self) -> bool:
        return self._i >= len(self.recording.frames) and not self.loop

    def open(self) -> None:
        self._i = 0
        self._start = self.clock.now()

    def close(self) -> None:
        pass

    def poll(self, until: float) -> list[Frame]:
        frames = self.recording.frames
        if self._i >= len(frames):
            if not self.loop:
                return []
            period = 1.0 / (self.recording.rate_hz or 29.0)
            self._start += (frames[-1].t - self._t0) / self.speed + period / self.speed
            self._i = 0
            self.loops += 1
        src = frames[self._i]
        if self.timing == "fast":
            t = max(self.clock.now(), self._last_t + 1e-6)
        else:
            t = self._start + (src.t - self._t0) / self.speed
            if t > until:
                self.clock.sleep_until(until)
                return []
            self.clock.sleep_until(t)
        self._i += 1
        self._last_t = t
        return [Frame(t, dict(src.models), src.seq, received=t)]


def iter_model_poses(
    rec: Recording, model: str, reference: str | None = None
) -> Iterator[tuple[float, Any]]:
    """``(t, model2sensor)`` — or ``model2reference`` — of every frame where the model
    (and the reference) is visible."""
    from dpc.spatial import invert

    for f in rec.frames:
        s = f.models.get(model)
        if s is None or not s.visible or s.pose is None:
            continue
        if reference is None:
            yield f.t, s.pose
            continue
        r = f.models.get(reference)
        if r is None or not r.visible or r.pose is None:
            continue
        yield f.t, invert(r.pose) @ s.pose


def frame_from_measurement(
    measurement: Any, models: Iterable[str] = (), seq: int | None = None
) -> Frame:
    """A :class:`Frame` from any tracker's :class:`dpc.records.Measurement` (for
    ``dpc record`` with trackers other than ``ctrack``); ``models`` not in the
    measurement are recorded as invisible."""
    samples: dict[str, ModelSample] = {}
    for name, pose in measurement.poses.items():
        res = measurement.residual_mm.get(name) if measurement.residual_mm else None
        if not np.all(np.isfinite(pose)):
            samples[name] = ModelSample(name, False, None, None, res, problem="non-finite pose")
            continue
        samples[name] = ModelSample(name, True, pose, None, res)
    for name in models:
        if name not in samples:
            samples[name] = ModelSample(name, False)
    return Frame(measurement.timestamp, samples, seq, received=measurement.received)
