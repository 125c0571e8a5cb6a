"""The conformance checks: plain functions a plugin's tests call on its registered
records. See :mod:`dpc.testing` for the overview and ``docs/plugin-testing.md`` for
every rule, its name and its reason.

Units are dpc's: mm and degrees at every interface, seconds of the device's clock,
poses as 4×4 rigid transforms named ``a2b`` (a tracker's ``model2sensor``, a robot's
``tool2uframe``, a registrar's ``part2cloud``); corrections in the robot's user frame.
Time passes only through ``context.clock`` (``sleep``), so the same checks drive a
simulated device in simulated time and an emulator-backed one in real time.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import logging
import math
import typing
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from itertools import pairwise
from pathlib import Path
from types import ModuleType
from typing import Any, NoReturn

import numpy as np
from pydantic import BaseModel, ValidationError

from dpc.clock import Clock, SimClock
from dpc.devices import (
    Controller,
    DeviceContext,
    GroundTruth,
    Prober,
    Registrar,
    Registration,
    Robot,
    Tracker,
)
from dpc.errors import ConfigError, DpcError, PluginError
from dpc.plugin import ControllerType, DeviceType, RegistrarType, RobotType, TrackerType
from dpc.records import Correction, Measurement, PoseError

__all__ = [
    "DEFAULT_RANGE_MM",
    "ConformanceError",
    "ConformanceReport",
    "RobotLimits",
    "check_config_schema",
    "check_controller_type",
    "check_plugin_module",
    "check_record",
    "check_registrar_type",
    "check_rigid_mm",
    "check_robot_type",
    "check_tracker_type",
    "make_context",
]

DEFAULT_RANGE_MM: tuple[float, float] = (50.0, 20_000.0)
"""Plausible distance (mm) of a tracked model from the sensor origin: a tracker sees
nothing closer than 5 cm nor farther than 20 m. A tracker reporting metres gives
|t| < 20 for everything in a cell, micrometres give |t| > 20 000 000: both fail."""

_RECORD_TYPES: dict[str, type[DeviceType]] = {
    "tracker": TrackerType,
    "robot": RobotType,
    "controller": ControllerType,
    "registrar": RegistrarType,
}
_PROTOCOLS: dict[str, type] = {
    "tracker": Tracker,
    "robot": Robot,
    "controller": Controller,
    "registrar": Registrar,
}
_UNKNOWN_KEY = "__dpc_conformance_unknown_key__"


# ---------------------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------------------


class ConformanceError(AssertionError):
    """A conformance rule is broken. ``subject`` names the device (``"tracker 'sim'"``),
    ``rule`` the rule (``"tracker.units_mm"``, see ``docs/plugin-testing.md``),
    ``detail`` what was seen."""

    def __init__(self, subject: str, rule: str, detail: str) -> None:
        super().__init__(f"{subject}: rule {rule}: {detail}")
        self.subject = subject
        self.rule = rule
        self.detail = detail


@dataclass
class ConformanceReport:
    """What a passing check checked: rules ``passed``; rules that apply but could not
    be checked, with the reason (``skipped``: give the missing input to check them);
    optional capabilities the device does not have (``not_applicable``)."""

    subject: str
    passed: list[str] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)
    not_applicable: dict[str, str] = field(default_factory=dict)

    def __str__(self) -> str:
        lines = [f"{self.subject}: {len(self.passed)} rules passed"]
        lines += [f"  skipped {rule}: {why}" for rule, why in self.skipped.items()]
        lines += [f"  n/a {rule}: {why}" for rule, why in self.not_applicable.items()]
        return "\n".join(lines)

    def merge(self, other: ConformanceReport, prefix: str = "") -> None:
        """Add ``other``'s results, their rule names prefixed with ``prefix``."""
        for rule in other.passed:
            if prefix + rule not in self.passed:
                self.passed.append(prefix + rule)
        self.skipped.update({prefix + k: v for k, v in other.skipped.items()})
        self.not_applicable.update({prefix + k: v for k, v in other.not_applicable.items()})


class _Checker:
    """Collects results; :meth:`rule` turns an unexpected exception into a failure of
    that rule, naming the device."""

    def __init__(self, subject: str) -> None:
        self.subject = subject
        self.report = ConformanceReport(subject)

    def fail(self, rule: str, detail: str) -> NoReturn:
        raise ConformanceError(self.subject, rule, detail)

    def ok(self, rule: str) -> None:
        if rule not in self.report.passed and rule not in self.report.skipped:
            self.report.passed.append(rule)

    def skip(self, rule: str, why: str) -> None:
        self.report.skipped[rule] = why

    def not_applicable(self, rule: str, why: str) -> None:
        self.report.not_applicable[rule] = why

    def require(self, condition: bool, rule: str, detail: str) -> None:
        if not condition:
            self.fail(rule, detail)

    @contextmanager
    def rule(self, rule: str, doing: str = "") -> Iterator[None]:
        try:
            yield
        except ConformanceError:
            raise
        except Exception as exc:
            what = f" {doing}" if doing else ""
            raise ConformanceError(
                self.subject, rule, f"raised{what}: {type(exc).__name__}: {exc}"
            ) from exc
        self.ok(rule)


# ---------------------------------------------------------------------------------------
# Contexts
# ---------------------------------------------------------------------------------------


class _ManagerBuilder:
    """``DeviceContext.builder`` of a test context with its own plugin manager: builds
    another device (e.g. the inner controller of a wrapping one) from ``{plugin,
    config}`` through that manager, with the same context."""

    def __init__(self, context: DeviceContext, manager: Any) -> None:
        self.context = context
        self.manager = manager

    def __call__(self, kind: str, ref: Any) -> Any:
        if isinstance(ref, Mapping):
            name, raw = ref.get("plugin"), ref.get("config") or {}
        else:
            name, raw = getattr(ref, "plugin", None), getattr(ref, "config", None) or {}
        if not isinstance(name, str):
            raise ConfigError(f"cannot build a {kind} from {ref!r}: it names no plugin")
        registered = self.manager.get(kind, name)
        try:
            config = registered.type.config.model_validate(raw)
        except ValidationError as exc:
            raise ConfigError(f"{kind} {name!r}: invalid config: {exc}") from None
        return registered.type.factory(config, self.context)


def make_context(
    seed: int | None = 0,
    clock: Clock | None = None,
    part: Any = None,
    *,
    base_dir: str | Path | None = None,
    log: logging.Logger | None = None,
    manager: Any = None,
) -> DeviceContext:
    """A :class:`dpc.devices.DeviceContext` as a job gives a factory.

    :param seed: simulation seed (None: not reproducible).
    :param clock: the job clock; default a fresh :class:`dpc.clock.SimClock` at 0 s
        (simulated time). Pass :class:`dpc.clock.RealClock` for devices that run in
        real time (emulators over loopback, hardware).
    :param part: the recipe's part: a :class:`dpc.part.PartSpec`, a part file
        (YAML, mm) or None.
    :param base_dir: the recipe's folder, against which plugins resolve file names.
    :param manager: the plugin manager a wrapping device builds inner devices with
        (``context.build``); default the process-wide one (the installed plugins).
    """
    if isinstance(part, str | Path):
        from dpc.part import load_part

        part = load_part(part)
    context = DeviceContext(
        clock=clock if clock is not None else SimClock(),
        seed=seed,
        part=part,
        base_dir=Path(base_dir) if base_dir is not None else None,
        log=log or logging.getLogger("dpc.testing"),
    )
    if manager is not None:
        context.builder = _ManagerBuilder(context, manager)
    return context


def _fresh(context: DeviceContext) -> DeviceContext:
    """The same context (clock, seed, part) with an empty resource blackboard, for a
    second device instance that must not join the first one's shared objects."""
    new = dataclasses.replace(context, resources={})
    builder = getattr(context, "builder", None)
    if isinstance(builder, _ManagerBuilder):
        new.builder = _ManagerBuilder(new, builder.manager)
    return new


# ---------------------------------------------------------------------------------------
# Geometry
# ---------------------------------------------------------------------------------------


def _rigid_problem(T: Any, tol: float) -> str | None:
    try:
        A = np.asarray(T, dtype=float)
    except (TypeError, ValueError) as exc:
        return f"is not a numeric array ({exc})"
    if A.shape != (4, 4):
        return f"has shape {A.shape}, expected (4, 4)"
    if not np.all(np.isfinite(A)):
        return "contains NaN or infinity"
    if not np.allclose(A[3], [0.0, 0.0, 0.0, 1.0], atol=tol):
        return f"last row is {A[3].tolist()}, expected [0, 0, 0, 1]"
    R = A[:3, :3]
    err = float(np.max(np.abs(R @ R.T - np.eye(3))))
    if err > tol:
        return f"rotation part is not orthonormal (|R·Rᵀ − I| = {err:.2e}; scaled or sheared?)"
    det = float(np.linalg.det(R))
    if det < 0:
        return f"rotation part has det {det:+.6f} (a reflection, e.g. a left-handed frame)"
    return None


def check_rigid_mm(
    T: Any,
    name: str = "pose",
    *,
    range_mm: tuple[float, float] | None = None,
    tol: float = 1e-6,
) -> np.ndarray:
    """``T`` as a float 4×4 proper rigid transform (orthonormal rotation, det +1, last
    row 0 0 0 1, finite), else AssertionError naming ``name`` and why. With
    ``range_mm = (lo, hi)`` its translation length must lie in [lo, hi] mm."""
    problem = _rigid_problem(T, tol)
    if problem:
        raise AssertionError(f"{name} {problem}")
    A = np.asarray(T, dtype=float)
    if range_mm is not None:
        d = float(np.linalg.norm(A[:3, 3]))
        lo, hi = range_mm
        if not lo <= d <= hi:
            raise AssertionError(
                f"{name} is {d:.4g} from the origin, outside the plausible {lo:g}–{hi:g} mm"
                + (" (metres instead of mm?)" if d < lo else "")
            )
    return A


def _angle_deg(R: np.ndarray) -> float:
    c = (float(np.trace(R[:3, :3])) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def _wpr_matrix(w: float, p: float, r: float) -> np.ndarray:
    from dpc.spatial import wpr_to_matrix

    return wpr_to_matrix(w, p, r)


# ---------------------------------------------------------------------------------------
# Records and config schemas
# ---------------------------------------------------------------------------------------


def _models_in(annotation: Any, seen: set[type]) -> Iterator[type[BaseModel]]:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        if annotation in seen:
            return
        seen.add(annotation)
        yield annotation
        for f in annotation.model_fields.values():
            yield from _models_in(f.annotation, seen)
        return
    for arg in typing.get_args(annotation):
        yield from _models_in(arg, seen)


def _is_any(annotation: Any) -> bool:
    return annotation is Any or annotation is object


class _NotAValue:
    def __repr__(self) -> str:
        return "<not a value>"


def _error_names_field(exc: ValidationError, name: str) -> bool:
    return any(err.get("loc") and err["loc"][0] == name for err in exc.errors())


def check_config_schema(
    model: Any, *, base: Mapping[str, Any] | None = None, subject: str | None = None
) -> ConformanceReport:
    """Rules ``config.*`` on a plugin's config schema (a pydantic model class):
    strict (``extra="forbid"``, nested models too), every field described, JSON
    Schema generates, the defaults validate and survive a JSON round trip (or, with
    required fields, ``{}`` fails naming them), unknown keys and wrong types fail
    with a :class:`pydantic.ValidationError` naming the field. ``base`` is a valid
    config (mapping) to build the bad ones from; default ``{}``."""
    ck = _Checker(subject or f"config {getattr(model, '__name__', model)!r}")
    if not (isinstance(model, type) and issubclass(model, BaseModel)):
        ck.fail("config.model", f"{model!r} is not a pydantic BaseModel class")
    ck.ok("config.model")

    models = list(_models_in(model, set()))
    lax = [m.__name__ for m in models if m.model_config.get("extra") != "forbid"]
    ck.require(
        not lax,
        "config.forbid_extra",
        f"{', '.join(lax)} accept unknown keys: a misspelled option would be ignored; "
        'set model_config = ConfigDict(extra="forbid")',
    )
    undocumented = [
        f"{m.__name__}.{name}"
        for m in models
        for name, f in m.model_fields.items()
        if not (f.description and f.description.strip())
    ]
    ck.require(
        not undocumented,
        "config.descriptions",
        f"fields without a description: {', '.join(undocumented)} "
        "(Field(..., description=...): `dpc schema` and docs/recipes.md show it)",
    )
    ck.ok("config.descriptions")
    with ck.rule("config.json_schema", "generating the JSON Schema"):
        schema = model.model_json_schema()
        json.dumps(schema)
        ck.require(
            schema.get("additionalProperties") is False,
            "config.json_schema",
            "the JSON Schema allows additional properties",
        )

    required = [name for name, f in model.model_fields.items() if f.is_required()]
    if not required:
        with ck.rule("config.defaults", "validating the default config {}"):
            default = model.model_validate({})
            dumped = json.loads(default.model_dump_json(by_alias=True))
            again = model.model_validate(dumped)
            ck.require(
                again == default,
                "config.defaults",
                "the default config changes in a JSON round trip (model_dump_json → model_validate)",
            )
    else:
        try:
            model.model_validate({})
        except ValidationError as exc:
            missing = [n for n in required if not _error_names_field(exc, n)]
            ck.require(
                not missing,
                "config.defaults",
                f"an empty config fails without naming the required {', '.join(missing)}",
            )
        else:
            ck.fail("config.defaults", f"required fields {required} but {{}} validates")
        ck.ok("config.defaults")

    base = dict(base or {})
    try:
        model.model_validate({**base, _UNKNOWN_KEY: 1})
    except ValidationError as exc:
        ck.require(
            _UNKNOWN_KEY in str(exc),
            "config.forbid_extra",
            f"an unknown key fails without being named: {exc}",
        )
    else:
        ck.fail("config.forbid_extra", f"an unknown key {_UNKNOWN_KEY!r} was accepted")
    ck.ok("config.forbid_extra")

    wrong: list[str] = []
    for name, f in model.model_fields.items():
        if _is_any(f.annotation):
            continue
        key = f.alias or name
        try:
            model.model_validate({**base, key: _NotAValue()})
        except ValidationError as exc:
            if not _error_names_field(exc, key):
                wrong.append(f"{key} (error does not name it: {exc})")
        except Exception as exc:
            wrong.append(f"{key} (raised {type(exc).__name__} instead of ValidationError: {exc})")
        else:
            wrong.append(f"{key} (accepted an arbitrary object)")
    ck.require(
        not wrong,
        "config.rejects_bad_values",
        "a value of the wrong type is not a clear ValidationError for: " + "; ".join(wrong),
    )
    ck.ok("config.rejects_bad_values")
    return ck.report


def check_record(record: Any, kind: str | None = None) -> ConformanceReport:
    """Rules ``record.*`` and ``config.*``: ``record`` is the right
    :class:`dpc.plugin.DeviceType` for ``kind`` (default: its own kind) with a name, a
    one-line description, a factory callable as ``factory(config, context)`` and a
    well-formed config schema (:func:`check_config_schema`)."""
    kind = kind or getattr(record, "kind", None)
    if kind not in _RECORD_TYPES:
        raise ConformanceError(
            f"record {record!r}", "record.type", f"unknown kind {kind!r}: {sorted(_RECORD_TYPES)}"
        )
    want = _RECORD_TYPES[kind]
    ck = _Checker(f"{kind} {getattr(record, 'name', '?')!r}")
    ck.require(
        isinstance(record, want),
        "record.type",
        f"a {kind} is registered with a dpc.plugin.{want.__name__}, got {type(record).__name__}",
    )
    ck.ok("record.type")
    desc = record.description
    ck.require(
        isinstance(desc, str) and desc.strip() != "" and "\n" not in desc,
        "record.description",
        f"description must be one non-empty line (`dpc plugins` lists it), got {desc!r}",
    )
    ck.ok("record.description")
    try:
        inspect.signature(record.factory).bind(None, None)
    except TypeError:
        ck.fail(
            "record.factory",
            f"factory{inspect.signature(record.factory)} cannot be called as factory(config, context)",
        )
    except ValueError:  # builtins without a signature: callable is all we can say
        pass
    ck.ok("record.factory")
    ck.report.merge(check_config_schema(record.config, subject=ck.subject))
    return ck.report


def _config(ck: _Checker, record: DeviceType, config: Any) -> tuple[BaseModel, dict[str, Any]]:
    """The validated config and the mapping it came from."""
    model = record.config
    if isinstance(config, model):
        return config, config.model_dump(by_alias=True, exclude_unset=True)
    raw = dict(config or {})
    try:
        return model.model_validate(raw), raw
    except ValidationError as exc:
        required = [n for n, f in model.model_fields.items() if f.is_required()]
        hint = f" (required: {', '.join(required)}: pass config=...)" if required else ""
        ck.fail("config.valid", f"the config to test with does not validate{hint}: {exc}")


def _check_bad_configs(
    ck: _Checker,
    record: DeviceType,
    bad_configs: Iterable[Mapping[str, Any]],
    context: DeviceContext,
    cleanup: Callable[[Any], None],
) -> None:
    """Rule ``config.errors``: each bad config fails with dpc's documented kinds —
    a ValidationError of the schema, or a ConfigError from the factory (a PluginError
    for a config naming an unknown plugin, e.g. a wrapping controller's inner one)."""
    bad = list(bad_configs)
    if not bad:
        ck.skip("config.errors", "no bad_configs given (device-level config errors unchecked)")
        return
    for raw in bad:
        try:
            config = record.config.model_validate(dict(raw))
        except ValidationError as exc:
            ck.require(str(exc).strip() != "", "config.errors", f"{raw!r}: empty message")
            continue
        try:
            device = record.factory(config, _fresh(context))
        except (ConfigError, PluginError) as exc:
            ck.require(
                bool(exc.message.strip()),
                "config.errors",
                f"{raw!r}: {type(exc).__name__} without a message",
            )
            continue
        except Exception as exc:
            kind = "a DpcError but" if isinstance(exc, DpcError) else "not a DpcError, and"
            ck.fail(
                "config.errors",
                f"bad config {dict(raw)!r}: the factory raised {type(exc).__name__} ({kind} not "
                f"dpc.errors.ConfigError): {exc}; raise ConfigError (exit code 2, a message "
                "saying what is wrong) for a config only the device can judge",
            )
        cleanup(device)
        ck.fail("config.errors", f"bad config {dict(raw)!r} was accepted by schema and factory")
    ck.ok("config.errors")


# ---------------------------------------------------------------------------------------
# Protocols
# ---------------------------------------------------------------------------------------


def _check_protocol(ck: _Checker, device: Any, kind: str) -> None:
    """Rule ``<kind>.protocol``: isinstance against the runtime-checkable Protocol, and
    every Protocol method callable with the Protocol's parameters by keyword (the
    engine calls e.g. ``read(timeout_s=...)``)."""
    proto = _PROTOCOLS[kind]
    rule = f"{kind}.protocol"
    if not isinstance(device, proto):
        missing = [
            n
            for n in list(vars(proto)) + list(proto.__annotations__)
            if not n.startswith("_") and not hasattr(device, n)
        ]
        ck.fail(
            rule,
            f"the factory returned {type(device).__name__}, which does not satisfy "
            f"dpc.devices.{proto.__name__}"
            + (f" (missing: {', '.join(missing)})" if missing else ""),
        )
    for name, member in vars(proto).items():
        if name.startswith("_") or not inspect.isfunction(member):
            continue
        impl = getattr(device, name)
        ck.require(callable(impl), rule, f"{name} is not callable")
        params = list(inspect.signature(member).parameters.values())[1:]
        kwargs = {p.name: object() for p in params if p.default is inspect.Parameter.empty}
        try:
            inspect.signature(impl).bind(**kwargs)
        except TypeError as exc:
            want = ", ".join(p.name for p in params)
            ck.fail(
                rule,
                f"{name}{inspect.signature(impl)} cannot be called as {name}({want}) "
                f"(the Protocol's parameters, by keyword): {exc}",
            )
        except ValueError:
            pass
    ck.ok(rule)


def _positive_number(ck: _Checker, rule: str, name: str, value: Any, hi: float) -> float:
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    ck.require(
        ok and math.isfinite(value) and 0.0 < value <= hi,
        rule,
        f"{name} must be a finite number in (0, {hi:g}], got {value!r}",
    )
    return float(value)


def _close_twice(ck: _Checker, device: Any, kind: str, rule: str) -> None:
    close = getattr(device, "close", None)
    if close is None:
        ck.not_applicable(rule, f"the {kind} has no close()")
        return
    with ck.rule(rule, "on the first close()"):
        close()
    with ck.rule(rule, "on a second close() (close must be idempotent)"):
        close()


def _quiet_close(device: Any) -> None:
    with suppress(Exception):
        close = getattr(device, "close", None)
        if close is not None:
            close()


def _build(ck: _Checker, record: DeviceType, config: BaseModel, context: DeviceContext) -> Any:
    try:
        return record.factory(config, context)
    except Exception as exc:
        ck.fail(
            "factory",
            f"factory(config, context) with a valid config raised {type(exc).__name__}: {exc}",
        )


def _close_unconnected(
    ck: _Checker, record: DeviceType, config: BaseModel, context: DeviceContext, kind: str
) -> None:
    """Rule ``<kind>.close_unconnected``: a device built but never connected (the job
    failed to build the next device) closes, twice."""
    rule = f"{kind}.close_unconnected"
    device = _build(ck, record, config, _fresh(context))
    _close_twice(ck, device, kind, rule)


# ---------------------------------------------------------------------------------------
# Trackers
# ---------------------------------------------------------------------------------------


def check_tracker_type(
    record: TrackerType,
    config: Mapping[str, Any] | BaseModel | None = None,
    context: DeviceContext | None = None,
    *,
    frames: int = 8,
    timeout_s: float | None = None,
    range_mm: tuple[float, float] = DEFAULT_RANGE_MM,
    probe_feature: str | None = None,
    probe_count: int = 3,
    truth_tolerance: tuple[float, float] = (5.0, 1.0),
    bad_configs: Iterable[Mapping[str, Any]] = (),
    rigid_tol: float = 1e-6,
) -> ConformanceReport:
    """Check a tracker plugin: the record and schema (:func:`check_record`), then a
    device from ``factory(config, context)``:

    - satisfies :class:`dpc.devices.Tracker` (``rate_hz`` a frame rate in Hz);
    - ``connect()`` then ``frames`` reads (each within ``timeout_s``, default
      max(2 s, 20 frame periods)) return :class:`dpc.records.Measurement` whose poses
      are proper rigid ``model2sensor`` transforms in mm, each at a distance from the
      sensor within ``range_mm`` (:data:`DEFAULT_RANGE_MM`); at least one model seen;
    - timestamps (s, the context clock) finite, never decreasing, strictly increasing
      for fresh frames, not after ``received`` nor after the clock's now; the median
      fresh-frame interval within 0.2–10 frame periods;
    - if the tracker offers :class:`dpc.devices.GroundTruth`: true poses are rigid mm
      transforms and the measured ones are within ``truth_tolerance`` (mm, deg) of
      them; if :class:`dpc.devices.Prober`: ``probe(probe_feature, probe_count)``
      gives ``probe_count``×3 finite points in mm (default feature:
      ``"<part name>/<first hole>"`` of ``context.part``, as the engine asks);
    - ``close()`` twice, also on an instance never connected; each of
      ``bad_configs`` fails with a ValidationError or a ConfigError.

    The default context is :func:`make_context` (simulated clock). Raises
    :class:`ConformanceError`; returns the report.
    """
    report = check_record(record, "tracker")
    ck = _Checker(report.subject)
    ck.report = report
    cfg, _ = _config(ck, record, config)
    ctx = context if context is not None else make_context()
    tracker = _build(ck, record, cfg, ctx)
    closed = False
    try:
        _check_protocol(ck, tracker, "tracker")
        rate = _positive_number(ck, "tracker.protocol", "rate_hz", tracker.rate_hz, 10_000.0)
        timeout = timeout_s if timeout_s is not None else max(2.0, 20.0 / rate)
        with ck.rule("tracker.connect", "in connect()"):
            tracker.connect()
        got: list[Measurement] = []
        for i in range(frames):
            with ck.rule("tracker.read", f"in read(timeout_s={timeout:g}) #{i + 1}"):
                m = tracker.read(timeout_s=timeout)
            now = ctx.clock.now()
            _check_measurement(ck, m, i, now, range_mm, rigid_tol)
            got.append(m)
        seen = sorted({name for m in got for name in m.poses})
        ck.require(
            bool(seen),
            "tracker.sees",
            f"no model visible in {frames} frames: units and frames cannot be checked "
            "(give a config or context in which the tracker sees something)",
        )
        ck.ok("tracker.sees")
        _check_timing(ck, got, rate)
        _check_ground_truth(ck, tracker, got[-1], range_mm, truth_tolerance, rigid_tol)
        feature = probe_feature
        part = ctx.part
        if feature is None and part is not None and getattr(part, "holes", None):
            feature = f"{part.name}/{part.holes[0].id}"
        _check_probe(ck, tracker, feature, probe_count, range_mm)
        closed = True
        _close_twice(ck, tracker, "tracker", "tracker.close")
    finally:
        if not closed:
            _quiet_close(tracker)
    _close_unconnected(ck, record, cfg, ctx, "tracker")
    _check_bad_configs(ck, record, bad_configs, ctx, _quiet_close)
    return ck.report


def _check_measurement(
    ck: _Checker,
    m: Any,
    index: int,
    now: float,
    range_mm: tuple[float, float],
    tol: float,
) -> None:
    where = f"frame #{index + 1}"
    ck.require(
        isinstance(m, Measurement),
        "tracker.measurement",
        f"read() returned {type(m).__name__}, expected dpc.records.Measurement",
    )
    ck.require(
        isinstance(m.poses, Mapping) and all(isinstance(k, str) for k in m.poses),
        "tracker.measurement",
        f"{where}: poses must map model names (str) to 4×4 arrays, got {m.poses!r}",
    )
    for name, value in dict(m.residual_mm).items():
        ck.require(
            isinstance(value, int | float) and math.isfinite(value) and value >= 0,
            "tracker.measurement",
            f"{where}: residual_mm[{name!r}] = {value!r} is not a finite length ≥ 0 (mm)",
        )
    ck.ok("tracker.measurement")
    for name, T in m.poses.items():
        problem = _rigid_problem(T, tol)
        ck.require(
            problem is None, "tracker.rigid", f"{where}: pose of {name!r} (model2sensor) {problem}"
        )
        d = float(np.linalg.norm(np.asarray(T, dtype=float)[:3, 3]))
        lo, hi = range_mm
        ck.require(
            lo <= d <= hi,
            "tracker.units_mm",
            f"{where}: model {name!r} is {d:.4g} from the sensor origin, outside the "
            f"plausible {lo:g}–{hi:g} mm"
            + (" — metres instead of millimetres?" if d < lo else "")
            + " (pass range_mm=... for an unusual cell)",
        )
    ck.ok("tracker.rigid")
    ck.ok("tracker.units_mm")
    t = m.timestamp
    ck.require(
        isinstance(t, int | float) and math.isfinite(t),
        "tracker.timestamps",
        f"{where}: timestamp {t!r} is not a finite time (s)",
    )
    if m.received is not None:
        ck.require(
            math.isfinite(m.received) and m.received >= t - 1e-9,
            "tracker.timestamps",
            f"{where}: received {m.received!r} s is before the exposure timestamp {t!r} s",
        )
    ck.require(
        t <= now + 1e-6,
        "tracker.timestamps",
        f"{where}: exposure timestamp {t:.6f} s is after the clock's now {now:.6f} s: "
        "timestamps must be on the job clock (context.clock) and frames must not come from the future",
    )


def _check_timing(ck: _Checker, got: Sequence[Measurement], rate: float) -> None:
    times = [m.timestamp for m in got]
    for i in range(1, len(times)):
        ck.require(
            times[i] >= times[i - 1],
            "tracker.timestamps",
            f"timestamps go backwards: frame #{i} at {times[i - 1]:.6f} s, "
            f"frame #{i + 1} at {times[i]:.6f} s",
        )
    fresh = [m.timestamp for m in got if not m.stale]
    for a, b in pairwise(fresh):
        ck.require(
            b > a,
            "tracker.timestamps",
            f"two fresh (not stale) frames share timestamp {a:.6f} s: mark a repeated frame stale",
        )
    ck.ok("tracker.timestamps")
    if len(fresh) < 3:
        ck.skip("tracker.rate", f"only {len(fresh)} fresh frames")
        return
    median = float(np.median(np.diff(fresh)))
    period = 1.0 / rate
    ck.require(
        0.2 * period <= median <= 10.0 * period,
        "tracker.rate",
        f"frames arrive every {median * 1e3:.4g} ms (median) but rate_hz = {rate:g} "
        f"says {period * 1e3:.4g} ms (timestamps in s? rate_hz in Hz?)",
    )
    ck.ok("tracker.rate")


def _check_ground_truth(
    ck: _Checker,
    tracker: Any,
    last: Measurement,
    range_mm: tuple[float, float],
    tolerance: tuple[float, float],
    tol: float,
) -> None:
    rule = "tracker.ground_truth"
    if not isinstance(tracker, GroundTruth):
        ck.not_applicable(rule, "no true_poses() (optional: simulated trackers)")
        return
    with ck.rule(rule, "in true_poses()"):
        truth = tracker.true_poses()
    ck.require(isinstance(truth, Mapping), rule, f"true_poses() returned {type(truth).__name__}")
    for name, T in truth.items():
        problem = _rigid_problem(T, tol)
        ck.require(problem is None, rule, f"true pose of {name!r} {problem}")
        d = float(np.linalg.norm(np.asarray(T, dtype=float)[:3, 3]))
        ck.require(
            range_mm[0] <= d <= range_mm[1],
            rule,
            f"true pose of {name!r} is {d:.4g} from the sensor, outside {range_mm} mm",
        )
    common = [n for n in last.poses if n in truth]
    ck.require(
        bool(common) or not last.poses,
        rule,
        f"measured models {sorted(last.poses)} have no true pose (true: {sorted(truth)})",
    )
    for name in common:
        M, T = np.asarray(last.poses[name], float), np.asarray(truth[name], float)
        dmm = float(np.linalg.norm(M[:3, 3] - T[:3, 3]))
        ddeg = _angle_deg(M[:3, :3] @ T[:3, :3].T)
        ck.require(
            dmm <= tolerance[0] and ddeg <= tolerance[1],
            rule,
            f"measured {name!r} is {dmm:.3f} mm / {ddeg:.3f}° from its true pose (tolerance "
            f"{tolerance[0]:g} mm / {tolerance[1]:g}°): same frame and units as the measurements?",
        )


def _check_probe(
    ck: _Checker, tracker: Any, feature: str | None, count: int, range_mm: tuple[float, float]
) -> None:
    rule = "tracker.probe"
    if not isinstance(tracker, Prober):
        ck.not_applicable(rule, "no probe() (optional: trackers with a hand probe)")
        return
    if feature is None:
        ck.skip(rule, "no probe_feature given and no part with holes in the context")
        return
    with ck.rule(rule, f"in probe({feature!r}, {count})"):
        pts = np.asarray(tracker.probe(feature, count), dtype=float)
    ck.require(
        pts.shape == (count, 3),
        rule,
        f"probe({feature!r}, {count}) returned shape {pts.shape}, expected ({count}, 3)",
    )
    ck.require(np.all(np.isfinite(pts)), rule, "probed points contain NaN or infinity")
    d = np.linalg.norm(pts, axis=1)
    ck.require(
        bool(np.all((d >= range_mm[0]) & (d <= range_mm[1]))),
        rule,
        f"probed points lie {d.min():.4g}–{d.max():.4g} from the sensor origin, outside "
        f"{range_mm[0]:g}–{range_mm[1]:g} mm (metres?)",
    )


# ---------------------------------------------------------------------------------------
# Robots
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RobotLimits:
    """A robot's documented offset limits; None: the robot has no such limit.

    ``max_offset_mm`` / ``max_offset_deg``: the largest position part (length, mm) and
    W,P,R (largest |component|, deg) of one offset — more is clamped or refused.
    ``max_mm_per_itp`` / ``max_deg_per_itp``: the most the robot executes in one
    interpolation period (mm of path, deg of rotation angle).
    """

    max_offset_mm: float | None = None
    max_offset_deg: float | None = None
    max_mm_per_itp: float | None = None
    max_deg_per_itp: float | None = None

    @classmethod
    def from_config(cls, config: Any) -> RobotLimits:
        """The limits a config states in fields of these names (the convention)."""

        def num(name: str) -> float | None:
            value = getattr(config, name, None)
            return float(value) if isinstance(value, int | float) and value > 0 else None

        return cls(*(num(f.name) for f in dataclasses.fields(cls)))

    @property
    def any(self) -> bool:
        return any(getattr(self, f.name) is not None for f in dataclasses.fields(self))


def check_robot_type(
    record: RobotType,
    config: Mapping[str, Any] | BaseModel | None = None,
    context: DeviceContext | None = None,
    *,
    limits: RobotLimits | None = None,
    tool_move_mm: float = 2.0,
    drain_timeout_s: float | None = None,
    bad_configs: Iterable[Mapping[str, Any]] = (),
    tol_mm: float = 0.01,
    tol_deg: float = 0.01,
    rigid_tol: float = 1e-6,
) -> ConformanceReport:
    """Check a robot plugin (DPM semantics: incremental uframe offsets, mm and deg,
    executed over interpolation periods of ``itp_s``):

    - the record and schema; the device satisfies :class:`dpc.devices.Robot`,
      ``itp_s`` in seconds (0 < itp ≤ 0.1);
    - ``pose()`` / ``flange_pose()`` are rigid mm transforms; ``move_tool`` by
      ``tool_move_mm`` along tool −Z moves the commanded pose that far in the tool
      frame, ``move_to`` brings it back (``tol_mm``, ``tol_deg``);
    - ``apply()`` outside stationary tracking is refused (a DpcError) and moves nothing;
    - limits (``limits``, default :meth:`RobotLimits.from_config`; at least one is
      needed): an offset of 1.5× ``max_offset`` is refused (DpcError, nothing moves) or
      clamped: what is executed never exceeds the limit, nor the per-ITP rate, and is
      executed in the direction asked; ``pending()`` right after ``apply()`` is
      non-zero and no more than the request, and reaches zero within
      ``drain_timeout_s`` of clock time;
    - ``stop_tracking()`` with offsets pending is refused (DpcError); ``force=True``
      discards them (``pending()`` zero, no motion after); a second ``stop_tracking()``
      when not tracking is a no-op;
    - ``close()`` twice, also on an instance never connected; ``bad_configs`` fail
      with a ValidationError or a ConfigError.

    Time passes only by ``context.clock.sleep`` (simulated or real).
    """
    report = check_record(record, "robot")
    ck = _Checker(report.subject)
    ck.report = report
    cfg, _ = _config(ck, record, config)
    ctx = context if context is not None else make_context()
    lim = limits if limits is not None else RobotLimits.from_config(cfg)
    if not lim.any:
        ck.fail(
            "robot.limits",
            "cannot tell the robot's offset limits: pass limits=RobotLimits(...) or name config "
            "fields max_offset_mm / max_offset_deg / max_mm_per_itp / max_deg_per_itp",
        )
    robot = _build(ck, record, cfg, ctx)
    closed = False
    try:
        _check_protocol(ck, robot, "robot")
        itp = _positive_number(ck, "robot.protocol", "itp_s (s)", robot.itp_s, 0.1)
        with ck.rule("robot.connect", "in connect()"):
            robot.connect()
        _check_robot_poses(ck, robot, tool_move_mm, tol_mm, tol_deg, rigid_tol)
        _check_apply_outside_tracking(ck, robot, ctx.clock, itp, tol_mm, tol_deg)
        with ck.rule("robot.tracking", "in start_tracking()"):
            robot.start_tracking()
        with ck.rule("robot.pending", "in pending() after start_tracking()"):
            p0 = robot.pending()
        _require_correction(ck, "robot.pending", "pending()", p0)
        ck.require(
            p0.position_mm <= tol_mm and p0.orientation_deg <= tol_deg,
            "robot.pending",
            f"pending() is {tuple(p0)} right after start_tracking(), expected zero",
        )
        _check_limits(ck, robot, ctx.clock, itp, lim, drain_timeout_s, tol_mm, tol_deg)
        _check_stop_tracking(ck, robot, ctx.clock, itp, lim, tol_mm, tol_deg)
        closed = True
        _close_twice(ck, robot, "robot", "robot.close")
    finally:
        if not closed:
            _quiet_close(robot)
    _close_unconnected(ck, record, cfg, ctx, "robot")
    _check_bad_configs(ck, record, bad_configs, ctx, _quiet_close)
    return ck.report


def _require_correction(ck: _Checker, rule: str, what: str, value: Any) -> None:
    ck.require(
        isinstance(value, Correction) and all(math.isfinite(v) for v in value),
        rule,
        f"{what} returned {value!r}, expected a finite dpc.records.Correction (mm, deg)",
    )


def _pose(ck: _Checker, robot: Any, rule: str, tol: float) -> np.ndarray:
    with ck.rule(rule, "in pose()"):
        T = robot.pose()
    problem = _rigid_problem(T, tol)
    ck.require(problem is None, rule, f"pose() (tool2uframe) {problem}")
    return np.asarray(T, dtype=float)


def _check_robot_poses(
    ck: _Checker, robot: Any, move_mm: float, tol_mm: float, tol_deg: float, tol: float
) -> None:
    p0 = _pose(ck, robot, "robot.pose", tol)
    with ck.rule("robot.pose", "in flange_pose()"):
        F = robot.flange_pose()
    problem = _rigid_problem(F, tol)
    ck.require(problem is None, "robot.pose", f"flange_pose() (flange2uframe) {problem}")
    for name, T in (("pose()", p0), ("flange_pose()", np.asarray(F, float))):
        d = float(np.linalg.norm(T[:3, 3]))
        ck.require(
            d <= 20_000.0, "robot.pose", f"{name} is {d:.4g} mm from the uframe origin (µm?)"
        )
    rule = "robot.moves"
    offset = np.eye(4)
    offset[2, 3] = -move_mm
    with ck.rule(rule, f"in move_tool(offset of {-move_mm:g} mm along tool Z)"):
        robot.move_tool(offset)
    p1 = _pose(ck, robot, rule, tol)
    want = p0 @ offset
    dmm = float(np.linalg.norm(p1[:3, 3] - want[:3, 3]))
    moved = float(np.linalg.norm(p1[:3, 3] - p0[:3, 3]))
    ck.require(
        dmm <= tol_mm + 1e-3 * move_mm and _angle_deg(p1[:3, :3] @ want[:3, :3].T) <= tol_deg,
        rule,
        f"move_tool({-move_mm:g} mm along tool Z) moved the commanded tool {moved:.6g} mm, "
        f"{dmm:.4g} mm away from where asked (offsets are mm in the tool frame)",
    )
    with ck.rule(rule, "in move_to(the start pose)"):
        robot.move_to(p0)
    p2 = _pose(ck, robot, rule, tol)
    back = float(np.linalg.norm(p2[:3, 3] - p0[:3, 3]))
    ck.require(
        back <= tol_mm and _angle_deg(p2[:3, :3] @ p0[:3, :3].T) <= tol_deg,
        rule,
        f"move_to(start pose) ended {back:.4g} mm from it",
    )


def _check_apply_outside_tracking(
    ck: _Checker, robot: Any, clock: Clock, itp: float, tol_mm: float, tol_deg: float
) -> None:
    rule = "robot.apply_needs_tracking"
    before = _pose(ck, robot, rule, 1e-6)
    try:
        robot.apply(Correction(x=1.0))
    except DpcError:
        pass
    except Exception as exc:
        ck.fail(
            rule,
            f"apply() outside stationary tracking raised {type(exc).__name__}: {exc}; "
            "raise dpc.errors.DeviceError",
        )
    else:
        ck.fail(
            rule,
            "apply() before start_tracking() was accepted: offsets are only valid in "
            "stationary tracking (raise dpc.errors.DeviceError)",
        )
    clock.sleep(10 * itp)
    after = _pose(ck, robot, rule, 1e-6)
    ck.require(
        float(np.linalg.norm(after[:3, 3] - before[:3, 3])) <= tol_mm,
        rule,
        "a refused offset moved the robot",
    )
    ck.ok(rule)


def _request(lim: RobotLimits, factor: float) -> tuple[np.ndarray, np.ndarray]:
    """A correction ``factor`` times the per-offset limit (or 10·factor ITPs of the
    rate limit): position along a fixed oblique direction, rotation on W and P."""
    d = np.array([1.0, -0.5, 0.25]) / math.sqrt(1.3125)
    if lim.max_offset_mm is not None:
        lin = factor * lim.max_offset_mm * d
    else:
        lin = factor * 10.0 * (lim.max_mm_per_itp or 0.1) * d
    if lim.max_offset_deg is not None:
        rot = factor * lim.max_offset_deg * np.array([1.0, -0.5, 0.0])
    else:
        rot = factor * 10.0 * (lim.max_deg_per_itp or 0.02) * np.array([1.0, -0.5, 0.0])
    return lin, rot


def _clamped(lim: RobotLimits, lin: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = float(np.linalg.norm(lin))
    if lim.max_offset_mm is not None and n > lim.max_offset_mm:
        lin = lin * (lim.max_offset_mm / n)
    m = float(np.max(np.abs(rot)))
    if lim.max_offset_deg is not None and m > lim.max_offset_deg:
        rot = rot * (lim.max_offset_deg / m)
    return lin, rot


def _timed_pose(
    ck: _Checker, robot: Any, clock: Clock, rule: str
) -> tuple[float, np.ndarray, float]:
    t0 = clock.now()
    T = _pose(ck, robot, rule, 1e-6)
    return t0, T, clock.now()


def _check_limits(
    ck: _Checker,
    robot: Any,
    clock: Clock,
    itp: float,
    lim: RobotLimits,
    drain_timeout_s: float | None,
    tol_mm: float,
    tol_deg: float,
) -> None:
    rule = "robot.limits"
    lin, rot = _request(lim, 1.5)
    allowed_lin, allowed_rot = _clamped(lim, lin, rot)
    max_mm = float(np.linalg.norm(allowed_lin))
    max_deg = _angle_deg(_wpr_matrix(*allowed_rot))
    ask = Correction.from_array(np.concatenate([lin, rot]))
    start = _pose(ck, robot, rule, 1e-6)
    try:
        robot.apply(ask)
    except DpcError:
        clock.sleep(10 * itp)
        after = _pose(ck, robot, rule, 1e-6)
        ck.require(
            float(np.linalg.norm(after[:3, 3] - start[:3, 3])) <= tol_mm
            and _angle_deg(after[:3, :3] @ start[:3, :3].T) <= tol_deg,
            rule,
            "an offset over the limit was refused but the robot moved",
        )
        ck.ok(rule)
        ck.skip("robot.rate", "the offset over the limit was refused: nothing executed")
        return
    except Exception as exc:
        ck.fail(rule, f"apply({tuple(ask)}) raised {type(exc).__name__}: {exc}")
    with ck.rule("robot.pending", "in pending() right after apply()"):
        p = robot.pending()
    _require_correction(ck, "robot.pending", "pending()", p)
    ck.require(
        p.position_mm > tol_mm or p.orientation_deg > tol_deg,
        "robot.pending",
        f"pending() is {tuple(p)} right after apply({tuple(ask)}): offsets are executed over "
        "interpolation periods and what is not yet executed must be reported",
    )
    ck.require(
        p.position_mm <= float(np.linalg.norm(lin)) + tol_mm
        and p.orientation_deg <= float(np.max(np.abs(rot))) + tol_deg,
        "robot.pending",
        f"pending() {tuple(p)} is more than was applied {tuple(ask)}",
    )
    if drain_timeout_s is None:
        need = []
        if lim.max_mm_per_itp:
            need.append(max_mm / lim.max_mm_per_itp)
        if lim.max_deg_per_itp:
            need.append(max_deg / lim.max_deg_per_itp)
        drain_timeout_s = (3.0 * max(need) * itp + 2.0) if need else 5.0
    step = 4 * itp
    deadline = clock.now() + drain_timeout_s
    prev = _timed_pose(ck, robot, clock, rule)
    while True:
        clock.sleep(step)
        cur = _timed_pose(ck, robot, clock, rule)
        done_lin = float(np.linalg.norm(cur[1][:3, 3] - start[:3, 3]))
        done_rot = _angle_deg(cur[1][:3, :3] @ start[:3, :3].T)
        ck.require(
            done_lin <= max_mm + tol_mm and done_rot <= max_deg + tol_deg,
            rule,
            f"asked for {np.linalg.norm(lin):.3f} mm / {np.max(np.abs(rot)):.3f}° over the limits "
            f"({lim.max_offset_mm} mm, {lim.max_offset_deg}°); executed {done_lin:.3f} mm / "
            f"{done_rot:.3f}°: clamp or refuse, never execute beyond the limit",
        )
        itps = math.ceil((cur[2] - prev[0]) / itp + 1e-9) + 1
        seg_lin = float(np.linalg.norm(cur[1][:3, 3] - prev[1][:3, 3]))
        seg_rot = _angle_deg(cur[1][:3, :3] @ prev[1][:3, :3].T)
        if lim.max_mm_per_itp is not None:
            ck.require(
                seg_lin <= lim.max_mm_per_itp * itps + tol_mm,
                "robot.rate",
                f"moved {seg_lin:.4f} mm in at most {itps} ITPs of {itp * 1e3:g} ms: faster than "
                f"max_mm_per_itp {lim.max_mm_per_itp:g} mm",
            )
        if lim.max_deg_per_itp is not None:
            ck.require(
                seg_rot <= lim.max_deg_per_itp * itps + tol_deg,
                "robot.rate",
                f"turned {seg_rot:.4f}° in at most {itps} ITPs: faster than max_deg_per_itp "
                f"{lim.max_deg_per_itp:g}°",
            )
        prev = cur
        with ck.rule("robot.pending", "in pending() while offsets execute"):
            p = robot.pending()
        _require_correction(ck, "robot.pending", "pending()", p)
        if p.position_mm <= 1e-3 and p.orientation_deg <= 1e-3:
            break
        ck.require(
            clock.now() <= deadline,
            "robot.pending",
            f"pending() still {tuple(p)} after {drain_timeout_s:g} s of clock time: offsets are "
            "not consumed (or not driven by context.clock)",
        )
    if lim.max_mm_per_itp is None and lim.max_deg_per_itp is None:
        ck.skip("robot.rate", "no max_mm_per_itp / max_deg_per_itp given")
    else:
        ck.ok("robot.rate")
    end = _pose(ck, robot, rule, 1e-6)
    moved = end[:3, 3] - start[:3, 3]
    n = float(np.linalg.norm(moved))
    cos = float(moved @ lin) / (n * float(np.linalg.norm(lin))) if n > 0 else 0.0
    ck.require(
        n >= 0.5 * max_mm and cos >= 0.9,
        rule,
        f"accepted {tuple(ask)} but executed {moved.round(4).tolist()} mm: an accepted offset is "
        f"executed (clamped to {max_mm:.3f} mm) in the direction asked",
    )
    turned = _angle_deg(end[:3, :3] @ start[:3, :3].T)
    ck.require(
        turned >= 0.5 * max_deg,
        rule,
        f"accepted {tuple(ask)} but turned only {turned:.4f}° (clamped rotation: {max_deg:.4f}°)",
    )
    ck.ok(rule)
    ck.ok("robot.pending")


def _check_stop_tracking(
    ck: _Checker,
    robot: Any,
    clock: Clock,
    itp: float,
    lim: RobotLimits,
    tol_mm: float,
    tol_deg: float,
) -> None:
    rule = "robot.stop_tracking"
    lin, rot = _request(lim, 0.5)
    ask = Correction.from_array(np.concatenate([lin, rot]))
    with ck.rule(rule, f"in apply({tuple(ask)}) within the limits"):
        robot.apply(ask)
    with ck.rule("robot.pending", "in pending()"):
        p = robot.pending()
    ck.require(
        p.position_mm > tol_mm or p.orientation_deg > tol_deg,
        "robot.pending",
        f"pending() is {tuple(p)} right after apply({tuple(ask)})",
    )
    try:
        robot.stop_tracking()
    except DpcError:
        pass
    except Exception as exc:
        ck.fail(rule, f"stop_tracking() with pending offsets raised {type(exc).__name__}: {exc}")
    else:
        ck.fail(
            rule,
            f"stop_tracking() was accepted with {tuple(p)} pending: it must refuse "
            "(dpc.errors.DeviceError) unless force=True",
        )
    with ck.rule(rule, "in stop_tracking(force=True)"):
        robot.stop_tracking(force=True)
    clock.sleep(2 * itp)
    with ck.rule(rule, "in pending() after stop_tracking(force=True)"):
        p = robot.pending()
    ck.require(
        p.position_mm <= tol_mm and p.orientation_deg <= tol_deg,
        rule,
        f"pending() is {tuple(p)} after stop_tracking(force=True): force discards pending offsets",
    )
    a = _pose(ck, robot, rule, 1e-6)
    clock.sleep(10 * itp)
    b = _pose(ck, robot, rule, 1e-6)
    ck.require(
        float(np.linalg.norm(b[:3, 3] - a[:3, 3])) <= tol_mm
        and _angle_deg(b[:3, :3] @ a[:3, :3].T) <= tol_deg,
        rule,
        "the robot kept executing offsets after stop_tracking(force=True)",
    )
    with ck.rule(rule, "in a second stop_tracking() when not tracking (must be a no-op)"):
        robot.stop_tracking()


# ---------------------------------------------------------------------------------------
# Controllers
# ---------------------------------------------------------------------------------------

_ERRORS: tuple[tuple[float, ...], ...] = (
    (2.0, -1.0, 0.5, 0.3, -0.2, 0.1),
    (1.1, -0.55, 0.3, 0.16, -0.1, 0.05),
    (0.45, -0.2, 0.12, 0.06, -0.04, 0.02),
    (0.12, -0.06, 0.03, 0.02, -0.01, 0.006),
    (-0.03, 0.02, -0.01, -0.004, 0.003, -0.002),
    (0.011, -0.004, 0.006, 0.002, -0.001, 0.001),
    (3.0, 2.0, -1.5, -0.4, 0.3, 0.2),
    (1.4, 0.9, -0.7, -0.2, 0.12, 0.1),
    (0.3, 0.2, -0.15, -0.05, 0.03, 0.02),
    (0.02, 0.01, -0.01, -0.005, 0.002, 0.001),
)
"""A closed-loop-like error sequence (mm, deg): two approaches from a few mm and
tenths of a degree, overshoot, noise-level errors."""
_DTS: tuple[float, ...] = (0.0, 0.345, 0.345, 0.4, 0.3, 0.345, 0.0, 0.345, 0.5, 0.345)
_DISTURB: tuple[tuple[float, ...], ...] = (
    (-6.0, 4.0, 5.0, 1.5, -1.0, 0.8),
    (-0.07, 0.08, 0.09, 0.06, -0.07, 0.05),
    (-0.06, 0.07, 0.08, 0.05, -0.06, 0.04),
    (-0.05, 0.06, 0.07, 0.04, -0.05, 0.03),
)


def check_controller_type(
    record: ControllerType,
    config: Mapping[str, Any] | BaseModel | None = None,
    context: DeviceContext | None = None,
    *,
    errors: Sequence[tuple[Sequence[float], float]] | None = None,
    bad_configs: Iterable[Mapping[str, Any]] = (),
) -> ConformanceReport:
    """Check a controller plugin: the record and schema; the device satisfies
    :class:`dpc.devices.Controller`; every ``update(error, dt_s)`` returns a finite
    :class:`dpc.records.Correction` (mm, deg, uframe); it is deterministic (two
    instances fed the same ``errors`` — pairs of six error values (mm, deg) and dt (s)
    — give the same corrections, whatever a third one does meanwhile) and ``reset()``
    forgets everything (after other inputs, then reset, the same sequence gives the
    same corrections); after reset a zero error gives a zero correction and a
    single-axis error a correction of the same sign on that axis; ``close()`` twice if
    it has one; ``bad_configs`` fail with a ValidationError or a ConfigError.
    """
    report = check_record(record, "controller")
    ck = _Checker(report.subject)
    ck.report = report
    cfg, _ = _config(ck, record, config)
    ctx = context if context is not None else make_context()
    seq = (
        [(PoseError(*map(float, e)), float(dt)) for e, dt in errors]
        if errors is not None
        else [(PoseError(*e), dt) for e, dt in zip(_ERRORS, _DTS, strict=True)]
    )
    disturb = [(PoseError(*e), 0.345 if i else 0.0) for i, e in enumerate(_DISTURB)]
    first = _build(ck, record, cfg, ctx)
    second = _build(ck, record, cfg, _fresh(ctx))
    try:
        _check_protocol(ck, first, "controller")

        def run(c: Any, inputs: Sequence[tuple[PoseError, float]], what: str) -> np.ndarray:
            out = []
            for k, (e, dt) in enumerate(inputs):
                with ck.rule("controller.output", f"in update() #{k + 1} of {what}"):
                    u = c.update(e, dt)
                _require_correction(ck, "controller.output", f"update({tuple(e)}, {dt})", u)
                out.append(tuple(u))
            return np.array(out, dtype=float)

        with ck.rule("controller.reset", "in reset()"):
            first.reset()
            second.reset()
        a = run(first, seq, "the test sequence")
        run(first, disturb, "a disturbing sequence")
        b = run(second, seq, "the test sequence on a second instance")
        _same(ck, "controller.deterministic", a, b, "two instances fed the same errors")
        with ck.rule("controller.reset", "in reset()"):
            first.reset()
        c = run(first, seq, "the test sequence after reset()")
        _same(ck, "controller.reset", a, c, "the same errors after other inputs and reset()")
        with ck.rule("controller.reset", "in reset()"):
            first.reset()
        d = run(first, seq, "the test sequence after a second reset()")
        _same(ck, "controller.reset", a, d, "the same errors after reset() twice")
        _check_controller_response(ck, first)
        _close_twice(ck, first, "controller", "controller.close")
    finally:
        _quiet_close(second)
    _check_bad_configs(ck, record, bad_configs, ctx, _quiet_close)
    return ck.report


def _same(ck: _Checker, rule: str, a: np.ndarray, b: np.ndarray, what: str) -> None:
    if a.shape == b.shape and np.allclose(a, b, rtol=0.0, atol=1e-12):
        ck.ok(rule)
        return
    k = int(np.argmax(np.any(~np.isclose(a, b, rtol=0.0, atol=1e-12), axis=1)))
    ck.fail(
        rule,
        f"{what} gave different corrections: update #{k + 1} gave {a[k].tolist()} then "
        f"{b[k].tolist()} (hidden state not reset, shared between instances, or randomness)",
    )


def _check_controller_response(ck: _Checker, c: Any) -> None:
    with ck.rule("controller.zero", "in reset(), update(zero error, 0)"):
        c.reset()
        u = c.update(PoseError(0, 0, 0, 0, 0, 0), 0.0)
    ck.require(
        bool(np.allclose(tuple(u), 0.0, atol=1e-9)),
        "controller.zero",
        f"a zero error right after reset() gave the correction {tuple(u)}",
    )
    ck.ok("controller.zero")
    for axis in range(6):
        for sign in (1.0, -1.0):
            e = [0.0] * 6
            e[axis] = sign * (1.0 if axis < 3 else 0.2)
            with ck.rule("controller.direction", f"in reset(), update({e}, 0)"):
                c.reset()
                u = tuple(c.update(PoseError(*e), 0.0))
            ck.require(
                u[axis] * sign > 0.0,
                "controller.direction",
                f"the error {e} (mm, deg) right after reset() gave {list(u)}: the correction "
                "must move that axis toward the target (same sign as the error)",
            )
    with ck.rule("controller.reset", "in reset()"):
        c.reset()
    ck.ok("controller.direction")


# ---------------------------------------------------------------------------------------
# Registrars
# ---------------------------------------------------------------------------------------


def check_registrar_type(
    record: RegistrarType,
    config: Mapping[str, Any] | BaseModel | None = None,
    context: DeviceContext | None = None,
    *,
    cloud: Any,
    part: Any,
    cloud_points: Any = None,
    truth: Any = None,
    tolerance: tuple[float, float] = (1.0, 1.0),
    repeat: bool = True,
    bad_configs: Iterable[Mapping[str, Any]] = (),
) -> ConformanceReport:
    """Check a registrar plugin on one ``cloud`` (what the engine passes: a file path;
    mm) and ``part`` (a :class:`dpc.part.PartSpec`): the record and schema; the device
    satisfies :class:`dpc.devices.Registrar`; ``register(cloud, part)`` returns a
    :class:`dpc.devices.Registration` with a rigid ``part2cloud`` (mm), a finite
    ``rmse_mm`` ≥ 0, ``fitness`` in [0, 1] and ``ambiguity`` None or ≥ 0; the part
    origin lies in the cloud's bounding box grown by the part's size (``cloud_points``,
    N×3 mm, or the cloud itself if it is an array); within ``tolerance`` (mm, deg) of
    ``truth`` (part2cloud) if given; the same result when repeated (``repeat``);
    ``close()`` twice if it has one; ``bad_configs`` fail with a ValidationError or a
    ConfigError.
    """
    report = check_record(record, "registrar")
    ck = _Checker(report.subject)
    ck.report = report
    cfg, _ = _config(ck, record, config)
    ctx = context if context is not None else make_context()
    registrar = _build(ck, record, cfg, ctx)
    try:
        _check_protocol(ck, registrar, "registrar")
        with ck.rule("registrar.result", "in register(cloud, part)"):
            reg = registrar.register(cloud, part)
        T = _check_registration(ck, reg)
        pts = cloud_points
        if pts is None and not isinstance(cloud, str | Path):
            pts = getattr(cloud, "points", cloud)
        _check_in_cloud(ck, T, pts, part)
        if truth is not None:
            G = check_rigid_mm(truth, "truth (part2cloud)")
            dmm = float(np.linalg.norm(T[:3, 3] - G[:3, 3]))
            ddeg = _angle_deg(T[:3, :3] @ G[:3, :3].T)
            ck.require(
                dmm <= tolerance[0] and ddeg <= tolerance[1],
                "registrar.truth",
                f"part2cloud is {dmm:.3f} mm / {ddeg:.3f}° from the truth (tolerance "
                f"{tolerance[0]:g} mm / {tolerance[1]:g}°)",
            )
            ck.ok("registrar.truth")
        else:
            ck.skip("registrar.truth", "no truth given")
        if repeat:
            with ck.rule("registrar.deterministic", "in a second register(cloud, part)"):
                again = registrar.register(cloud, part)
            T2 = _check_registration(ck, again)
            ck.require(
                float(np.max(np.abs(T2 - T))) <= 1e-6,
                "registrar.deterministic",
                "the same cloud and part registered twice gave different part2cloud "
                f"(max difference {float(np.max(np.abs(T2 - T))):.3g}): seed any randomness",
            )
            ck.ok("registrar.deterministic")
        _close_twice(ck, registrar, "registrar", "registrar.close")
    finally:
        _quiet_close(registrar)
    _check_bad_configs(ck, record, bad_configs, ctx, _quiet_close)
    return ck.report


def _check_registration(ck: _Checker, reg: Any) -> np.ndarray:
    rule = "registrar.result"
    ck.require(
        isinstance(reg, Registration),
        rule,
        f"register() returned {type(reg).__name__}, expected dpc.devices.Registration",
    )
    problem = _rigid_problem(reg.part2cloud, 1e-6)
    ck.require(problem is None, rule, f"part2cloud {problem}")
    ck.require(
        isinstance(reg.rmse_mm, int | float) and math.isfinite(reg.rmse_mm) and reg.rmse_mm >= 0,
        rule,
        f"rmse_mm {reg.rmse_mm!r} is not a finite length ≥ 0 (mm)",
    )
    ck.require(
        isinstance(reg.fitness, int | float) and 0.0 <= reg.fitness <= 1.0,
        rule,
        f"fitness {reg.fitness!r} is not a fraction in [0, 1]",
    )
    ck.require(
        reg.ambiguity is None
        or (
            isinstance(reg.ambiguity, int | float)
            and math.isfinite(reg.ambiguity)
            and reg.ambiguity >= 0
        ),
        rule,
        f"ambiguity {reg.ambiguity!r} is neither None nor a finite number ≥ 0",
    )
    ck.require(
        isinstance(reg.details, dict), rule, f"details is {type(reg.details).__name__}, not a dict"
    )
    return np.asarray(reg.part2cloud, dtype=float)


def _check_in_cloud(ck: _Checker, T: np.ndarray, points: Any, part: Any) -> None:
    rule = "registrar.units_mm"
    try:
        pts = np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        pts = None
    if pts is None or pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        ck.skip(rule, "no cloud_points (N×3, mm) to compare the part position with")
        return
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    size = float(max(getattr(part, "size", (0.0,)) or (0.0,)))
    lo, hi = pts.min(axis=0) - size, pts.max(axis=0) + size
    t = T[:3, 3]
    ck.require(
        bool(np.all((t >= lo) & (t <= hi))),
        rule,
        f"the part origin {t.round(3).tolist()} lies outside the cloud's bounding box "
        f"{lo.round(1).tolist()}–{hi.round(1).tolist()} mm grown by the part size: wrong units "
        "or the inverse transform (cloud2part)?",
    )
    ck.ok(rule)


# ---------------------------------------------------------------------------------------
# Modules
# ---------------------------------------------------------------------------------------


def check_plugin_module(module: ModuleType | object, name: str | None = None) -> ConformanceReport:
    """Check a plugin module as the plugin manager loads it (rule ``plugin.loads``):
    every ``dpc_*`` function is a known hook marked with ``@hookimpl``, the
    registration hooks return lists of the right records with unique names — else the
    manager would quarantine the plugin; then every record passes
    :func:`check_record` (rules prefixed ``"<kind> '<name>': "``). Devices are not
    built: use the ``check_<kind>_type`` functions with a config and context for that."""
    from dpc.manager import KINDS, PluginManager, Provider

    plugin = name or getattr(module, "__name__", type(module).__name__)
    ck = _Checker(f"plugin {plugin!r}")
    manager = PluginManager()
    try:
        problem = manager.register(module, Provider(plugin, "(tested)", "", plugin))
    except DpcError as exc:  # a manager that raises instead of quarantining
        ck.fail("plugin.loads", str(exc))
    if problem is not None:
        ck.fail(
            "plugin.loads", f"the plugin manager quarantines it: {problem.what} ({problem.hint})"
        )
    ck.ok("plugin.loads")
    for kind in KINDS:
        with ck.rule("plugin.loads", f"listing its {kind}s"):
            registered = manager.types(kind)
        for reg in registered.values():
            ck.report.merge(check_record(reg.type, kind), prefix=f"{kind} {reg.type.name!r}: ")
    return ck.report
