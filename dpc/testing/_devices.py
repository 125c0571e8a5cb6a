"""The steps every ``check_<kind>_type`` shares with its device: build it
(rule ``factory``), check it against its Protocol (``<kind>.protocol``), close it
twice (``<kind>.close``, ``<kind>.close_unconnected``), and small checks of the
values it returns."""

from __future__ import annotations

import inspect
import math
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from typing import Any

from pydantic import BaseModel

from dpc.devices import Controller, DeviceContext, Registrar, Robot, Tracker
from dpc.plugin import DeviceType
from dpc.records import Correction
from dpc.testing._checker import _Checker, _fresh, make_context
from dpc.testing.schema import _config, check_record

_PROTOCOLS: dict[str, type] = {
    "tracker": Tracker,
    "robot": Robot,
    "controller": Controller,
    "registrar": Registrar,
}


def _begin(
    record: DeviceType, kind: str, config: Any, context: DeviceContext | None
) -> tuple[_Checker, BaseModel, DeviceContext]:
    """The start of every ``check_<kind>_type``: the record and its schema
    (:func:`check_record`), the validated config, and the context (default
    :func:`make_context`)."""
    report = check_record(record, kind)
    ck = _Checker(report.subject)
    ck.report = report
    cfg, _ = _config(ck, record, config)
    ctx = context if context is not None else make_context()
    return ck, cfg, ctx


def _build(ck: _Checker, record: DeviceType, config: BaseModel, context: DeviceContext) -> Any:
    try:
        return record.factory(config, context)
    except Exception as exc:
        ck.fail(
            "factory",
            f"factory(config, context) with a valid config raised {type(exc).__name__}: {exc}",
        )


@contextmanager
def _device_under_test(
    ck: _Checker, record: DeviceType, config: BaseModel, context: DeviceContext, kind: str
) -> Iterator[Any]:
    """The device built from ``config`` and checked against its Protocol (rule
    ``<kind>.protocol``); after the block it is closed twice (rule ``<kind>.close``),
    or, if the block failed, closed quietly."""
    device = _build(ck, record, config, context)
    closed = False
    try:
        _check_protocol(ck, device, kind)
        yield device
        closed = True
        _close_twice(ck, device, kind, f"{kind}.close")
    finally:
        if not closed:
            _quiet_close(device)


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


def _close_unconnected(
    ck: _Checker, record: DeviceType, config: BaseModel, context: DeviceContext, kind: str
) -> None:
    """Rule ``<kind>.close_unconnected``: a device built but never connected (the job
    failed to build the next device) closes, twice."""
    rule = f"{kind}.close_unconnected"
    device = _build(ck, record, config, _fresh(context))
    _close_twice(ck, device, kind, rule)


def _require_correction(ck: _Checker, rule: str, what: str, value: Any) -> None:
    ck.require(
        isinstance(value, Correction) and all(math.isfinite(v) for v in value),
        rule,
        f"{what} returned {value!r}, expected a finite dpc.records.Correction (mm, deg)",
    )
