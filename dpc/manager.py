"""Plugin discovery and the registry of device types.

Plugins are found through the ``dpc`` entry-point group; dpc's built-ins are
declared there too, so they load exactly like third-party plugins.
``DPC_DISABLED_PLUGINS`` (comma-separated entry-point names) skips plugins;
``DPC_PLUGIN_AUTOLOAD=0`` loads only dpc's own built-ins (used by the test suite).

The manager is strict about what a plugin declares but isolates a broken plugin
from the others. A plugin that cannot be imported, has a ``dpc_*`` function that is
no hook (or a hook without ``@hookimpl``), whose registration hook raises or
returns something other than its record type, or whose entry-point name is taken is
*quarantined*: it is not registered at all, a :class:`PluginProblem` names it (its
distribution and module, what went wrong, ``DPC_DISABLED_PLUGINS=<name>``), and the
other plugins' types stay usable. A device name two plugins register is
*ambiguous*: using it is an error naming both providers, other names still work.
A ``dpc_cli_commands`` hook that raises costs only that plugin its commands
(:meth:`PluginManager.call_each`). A lifecycle hook that raises aborts the step,
as designed, with an error naming the plugin (:meth:`PluginManager.call_hook`).
"""

from __future__ import annotations

import difflib
import importlib
import inspect
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from importlib import metadata
from types import ModuleType, TracebackType
from typing import Any

import pluggy
from pydantic import ValidationError

from dpc import hookspecs
from dpc.errors import ConfigError, DpcError, PluginError, PluginHookError
from dpc.plugin import (
    PROJECT,
    ControllerType,
    DeviceType,
    PluginRef,
    RegistrarType,
    RobotType,
    StepType,
    TrackerType,
)
from dpc.recipe.schema import Recipe, recipe_model

ENTRY_POINT_GROUP = "dpc"
Record = DeviceType | StepType
"""What a registration hook returns: a device type or a step type."""
DEVICE_KINDS: dict[str, tuple[str, type[DeviceType]]] = {
    "tracker": ("dpc_trackers", TrackerType),
    "robot": ("dpc_robots", RobotType),
    "controller": ("dpc_controllers", ControllerType),
    "registrar": ("dpc_registrars", RegistrarType),
}
"""The device kinds: their registration hook and record type."""
KINDS: dict[str, tuple[str, type[DeviceType] | type[StepType]]] = {
    **DEVICE_KINDS,
    "step": ("dpc_steps", StepType),
}
"""Every kind of registered record (devices and recipe steps)."""


@dataclass(frozen=True)
class Provider:
    """Where a plugin came from: entry-point name, distribution and module."""

    plugin: str
    distribution: str
    version: str
    module: str

    def __str__(self) -> str:
        return f"{self.plugin} ({self.distribution} {self.version}, module {self.module})"


@dataclass(frozen=True)
class Registered:
    """A device (or step) type and the plugin that provided it."""

    type: Any
    """The registered record: a :class:`dpc.plugin.DeviceType` or :class:`dpc.plugin.StepType`."""
    provider: Provider


@dataclass(frozen=True)
class PluginProblem:
    """Something wrong with one plugin, found while loading or using it.

    ``quarantined`` is True when the plugin is not registered at all (it provides no
    device type, hook or command); False when it works except for what ``what``
    says (an ambiguous device name, its commands).
    """

    provider: Provider
    what: str
    hint: str
    quarantined: bool = True

    @property
    def plugin(self) -> str:
        """The plugin's entry-point name (what ``DPC_DISABLED_PLUGINS`` takes)."""
        return self.provider.plugin

    @property
    def distribution(self) -> str:
        """The distribution that installed the plugin, with its version."""
        return f"{self.provider.distribution} {self.provider.version}".strip()

    def __str__(self) -> str:
        return f"plugin {self.provider}: {self.what}"


class PluginManager:
    """dpc's plugin manager: loads plugins and resolves device types by kind and name."""

    def __init__(self) -> None:
        self.pm = pluggy.PluginManager(PROJECT)
        self.pm.add_hookspecs(hookspecs)
        self.providers: dict[str, Provider] = {}
        self.disabled: list[str] = []
        self._problems: list[PluginProblem] = []
        self._records: dict[str, dict[str, list[Record]]] = {}
        self._types: dict[str, dict[str, Registered]] | None = None
        self._ambiguous: dict[str, dict[str, list[Registered]]] = {kind: {} for kind in KINDS}

    @property
    def hook(self) -> Any:
        """pluggy's hook relay (``manager.hook.dpc_on_cycle(...)``)."""
        return self.pm.hook

    @property
    def problems(self) -> list[PluginProblem]:
        """Every problem found so far: quarantined plugins, ambiguous device names,
        commands that failed to install; in the order they were found."""
        self._merged()
        return list(self._problems)

    # -- loading -------------------------------------------------------------

    def register(self, module: ModuleType | object, provider: Provider) -> PluginProblem | None:
        """Register a plugin object (normally a module), validate its hooks and call
        its registration hooks. Returns None, or the problem that quarantined it."""
        if provider.plugin in self.providers:
            other = self.providers[provider.plugin]
            return self._quarantine(
                provider,
                f"the plugin name {provider.plugin!r} is taken by {other}",
                "uninstall one of the two distributions or rename its entry point "
                f"({disable_hint(provider.plugin)} would switch off both)",
            )
        bad = _check_names(module)
        if bad is not None:
            return self._quarantine(provider, *bad)
        try:
            self.pm.register(module, name=provider.plugin)
            self.pm.check_pending()
        except (pluggy.PluginValidationError, ValueError) as exc:
            if self.pm.has_plugin(provider.plugin):
                self.pm.unregister(name=provider.plugin)
            return self._quarantine(
                provider, str(exc), f"hooks are {', '.join(_hook_names())}; see docs/hooks.md"
            )
        records, what = self._registration_records(provider.plugin)
        if what is not None:
            self.pm.unregister(name=provider.plugin)
            return self._quarantine(provider, what)
        self.providers[provider.plugin] = provider
        self._records[provider.plugin] = records
        self._types = None
        return None

    def load_entrypoints(self) -> None:
        """Load every plugin of the ``dpc`` entry-point group, honouring
        ``DPC_DISABLED_PLUGINS`` and ``DPC_PLUGIN_AUTOLOAD``; a plugin that fails is
        quarantined (see :attr:`problems`)."""
        disabled = _disabled_names()
        autoload = os.environ.get("DPC_PLUGIN_AUTOLOAD", "1").strip().lower() not in {
            "0",
            "false",
            "no",
        }
        for ep in sorted(metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
            dist = ep.dist.name if ep.dist is not None else "?"
            version = ep.dist.version if ep.dist is not None else "?"
            if ep.name in disabled or (not autoload and dist != "dpc"):
                self.disabled.append(ep.name)
                continue
            provider = Provider(ep.name, dist, version, ep.value)
            try:
                module = ep.load()
            except Exception as exc:  # a broken third-party plugin must name itself
                self._quarantine(
                    provider, f"cannot import {ep.value!r}: {type(exc).__name__}: {exc}"
                )
                continue
            self.register(module, provider)

    def load_module(self, module_name: str, plugin: str | None = None) -> PluginProblem | None:
        """Register a module by import path (tests and ad-hoc plugins); returns None or
        the problem that quarantined it."""
        provider = Provider(plugin or module_name, "(local)", "", module_name)
        try:
            module = importlib.import_module(module_name)
        except Exception as exc:
            return self._quarantine(
                provider, f"cannot import {module_name!r}: {type(exc).__name__}: {exc}"
            )
        return self.register(module, provider)

    def _quarantine(
        self, provider: Provider, what: str, hint: str | None = None, quarantined: bool = True
    ) -> PluginProblem:
        """Record a problem of ``provider`` (once) and return it."""
        switch_off = disable_hint(provider.plugin)
        if hint is None:
            hint = f"fix or uninstall {provider.distribution}, or switch it off: {switch_off}"
        elif switch_off not in hint:
            hint = f"{hint}; or switch it off: {switch_off}"
        problem = PluginProblem(provider, what, hint, quarantined)
        if problem not in self._problems:
            self._problems.append(problem)
        return problem

    def _registration_records(self, plugin: str) -> tuple[dict[str, list[Record]], str | None]:
        """Call the registration hooks of one plugin: its records by kind, or what is
        wrong with them."""
        records: dict[str, list[Record]] = {}
        for kind, (hook_name, record_type) in KINDS.items():
            records[kind] = []
            for impl in getattr(self.pm.hook, hook_name).get_hookimpls():
                if impl.plugin_name != plugin:
                    continue
                if impl.hookwrapper or impl.wrapper:
                    return records, f"{hook_name} is a hook wrapper; registration hooks cannot be"
                try:
                    result = impl.function()
                except Exception as exc:
                    return records, f"hook {hook_name} raised {type(exc).__name__}: {exc}"
                if result is None:
                    continue
                if not isinstance(result, list | tuple):
                    return records, (
                        f"{hook_name} returned {type(result).__name__}, "
                        f"expected a list of {record_type.__name__}"
                    )
                for record in result:
                    if not isinstance(record, record_type):
                        return records, (
                            f"{hook_name} returned a {type(record).__name__} "
                            f"({_short(record)}), expected {record_type.__name__}"
                        )
                    if any(r.name == record.name for r in records[kind]):
                        return records, f"{hook_name} returned {kind} {record.name!r} twice"
                    records[kind].append(record)
        return records, None

    # -- calling hooks -------------------------------------------------------------

    def provider_of(self, plugin: str) -> Provider:
        """The provider of a registered plugin (a placeholder for an unknown one)."""
        return self.providers.get(plugin) or Provider(plugin, "?", "?", "?")

    def call_each(
        self, hook_name: str, only: str | None = None, **kwargs: Any
    ) -> list[PluginProblem]:
        """Call every implementation of ``hook_name`` (or only plugin ``only``'s) on its
        own, in pluggy's order: one that raises is recorded as a problem of its plugin
        (which stays registered) and the others still run. Returns the problems of
        this call."""
        found: list[PluginProblem] = []
        for impl in reversed(getattr(self.pm.hook, hook_name).get_hookimpls()):
            if only is not None and impl.plugin_name != only:
                continue
            provider = self.provider_of(impl.plugin_name)
            if impl.hookwrapper or impl.wrapper:
                what = f"{hook_name} is a hook wrapper, which dpc calls plugin by plugin: ignored"
                found.append(self._quarantine(provider, what, None, quarantined=False))
                continue
            try:
                impl.function(*(kwargs[name] for name in impl.argnames))
            except Exception as exc:
                what = f"hook {hook_name} raised {type(exc).__name__}: {exc}"
                found.append(self._quarantine(provider, what, None, quarantined=False))
        return found

    def call_hook(self, hook_name: str, **kwargs: Any) -> None:
        """Call a lifecycle hook (all implementations, through pluggy). An exception
        still propagates (it aborts the step, by design) but names the plugin whose
        implementation raised it: a :class:`DpcError` keeps its type with the plugin
        added to its message; any other exception becomes :class:`PluginHookError`."""
        caller = getattr(self.pm.hook, hook_name)
        try:
            caller(**kwargs)
        except DpcError as exc:
            who = self._culprit(caller.get_hookimpls(), exc.__traceback__)
            _add_origin(exc, f"raised by {hook_name} of plugin {who}")
            raise
        except Exception as exc:
            who = self._culprit(caller.get_hookimpls(), exc.__traceback__)
            plugin = who.plugin if isinstance(who, Provider) else "<name>"
            raise PluginHookError(
                f"{hook_name} of plugin {who} raised {type(exc).__name__}: {exc}",
                hint=f"a bug in that plugin: report it to its authors, or switch it off: "
                f"{disable_hint(plugin)}",
            ) from exc

    def _culprit(self, impls: list[Any], tb: TracebackType | None) -> Provider | str:
        """The plugin whose implementation (among ``impls``) is innermost in ``tb``."""
        codes: dict[Any, str] = {}
        for impl in impls:
            function = inspect.unwrap(getattr(impl.function, "__func__", impl.function))
            code = getattr(function, "__code__", None)
            if code is not None:
                codes[code] = impl.plugin_name
        found: str | None = None
        while tb is not None:
            found = codes.get(tb.tb_frame.f_code, found)
            tb = tb.tb_next
        if found is None:
            if len(impls) == 1:
                return self.provider_of(impls[0].plugin_name)
            names = ", ".join(str(self.provider_of(i.plugin_name)) for i in impls)
            return f"(one of {names})"
        return self.provider_of(found)

    # -- device types ------------------------------------------------------------

    def types(self, kind: str) -> dict[str, Registered]:
        """All usable device types of ``kind`` ("tracker", "robot", ...), by name
        (an ambiguous name is left out: see :meth:`get`)."""
        return self._merged()[kind]

    def ambiguous(self, kind: str) -> dict[str, list[Registered]]:
        """Device names of ``kind`` that more than one plugin registers, with every provider."""
        self._merged()
        return self._ambiguous[kind]

    def resolve(self, kind: str, ref: Any) -> tuple[Registered, Any]:
        """The device type named by a ``{plugin, config}`` reference and its config,
        validated (:class:`dpc.errors.ConfigError` with the reason if it is not).
        ``ref`` None: the kind's default type (:meth:`default`) with its default config."""
        if ref is None:
            ref = PluginRef(plugin=self.default(kind))
        ref = ref if isinstance(ref, PluginRef) else PluginRef.model_validate(ref)
        registered = self.get(kind, ref.plugin)
        try:
            config = registered.type.config.model_validate(ref.config)
        except ValidationError as exc:
            raise ConfigError(f"{kind} plugin {ref.plugin!r}: invalid config: {exc}") from None
        return registered, config

    def default(self, kind: str) -> str:
        """The name of the device type of ``kind`` that declares itself the default
        (``default=True``): what a recipe gets when it names none. PluginError when no
        installed plugin, or more than one, declares one."""
        found = sorted(
            name for name, reg in self.types(kind).items() if getattr(reg.type, "default", False)
        )
        if len(found) == 1:
            return found[0]
        known = ", ".join(sorted(self.types(kind))) or "none"
        if not found:
            raise PluginError(
                f"no installed {kind} plugin is the default one",
                hint=f"name one (installed {kind}s: {known}; `dpc plugins` lists them)",
            )
        raise PluginError(
            f"{len(found)} installed {kind} plugins declare themselves the default: "
            + ", ".join(repr(f) for f in found),
            hint=f"name one of them in the recipe ({kind}: {{plugin: ...}})",
        )

    def steps(self) -> dict[str, StepType]:
        """Every usable recipe step type, by its recipe key."""
        return {name: reg.type for name, reg in self.types("step").items()}

    def recipe_model(self) -> type[Recipe]:
        """The recipe schema of the installed plugins: their step kinds, and the
        controller one of them declares the default (none: a recipe must name one)."""
        steps = tuple(self.steps().values())
        if not steps:
            raise PluginError(
                "no recipe step kind is installed (dpc's own come from its plugin 'steps')",
                hint="reinstall dpc (pip install -e .), or do not switch off the plugin 'steps' "
                "(DPC_DISABLED_PLUGINS)",
            )
        try:
            controller: str | None = self.default("controller")
        except PluginError:
            controller = None
        return recipe_model(steps, controller)

    def builder(self, context: Any) -> Callable[[str, Any], Any]:
        """A :attr:`dpc.devices.DeviceContext.builder`: ``build(kind, ref)`` validates a
        ``{plugin, config}`` reference (None: the kind's default) with this manager and
        calls the plugin's factory with ``context``."""

        def build(kind: str, ref: Any) -> Any:
            registered, config = self.resolve(kind, ref)
            return registered.type.factory(config, context)

        return build

    def get(self, kind: str, name: str) -> Registered:
        """The device type ``name`` of ``kind``. PluginError if it is ambiguous (naming
        every provider) or unknown (with close matches, and the quarantined plugins
        that might have provided it)."""
        known = self.types(kind)
        if name in known:
            return known[name]
        clash = self._ambiguous[kind].get(name)
        if clash:
            providers = " and by ".join(str(r.provider) for r in clash)
            raise PluginError(
                f"{kind} plugin {name!r} is ambiguous: it is registered by {providers}",
                hint="switch one of them off: "
                + " or ".join(disable_hint(r.provider.plugin) for r in clash[1:] + clash[:1]),
            )
        close = difflib.get_close_matches(name, list(known), n=3)
        hint = (
            f"did you mean {' or '.join(repr(c) for c in close)}?"
            if close
            else (
                f"installed {kind}s: {', '.join(sorted(known)) or 'none'}; `dpc plugins` lists "
                "them (a plugin's appear once it is installed: pip install -e DIR)"
            )
        )
        message = f"unknown {kind} plugin {name!r}"
        broken = [p for p in self._problems if p.quarantined]
        if broken:
            likely = sorted(broken, key=lambda p: name not in p.plugin and name not in p.module)
            message += (
                f" ({len(broken)} plugin{'s' if len(broken) > 1 else ''} failed to load and "
                f"might provide it: " + "; ".join(str(p) for p in likely) + ")"
            )
        raise PluginError(message, hint=hint)

    def _merged(self) -> dict[str, dict[str, Registered]]:
        """The registered records of every plugin, by kind and name; records the
        names two plugins register as ambiguous (and as problems)."""
        if self._types is not None:
            return self._types
        out: dict[str, dict[str, Registered]] = {kind: {} for kind in KINDS}
        ambiguous: dict[str, dict[str, list[Registered]]] = {kind: {} for kind in KINDS}
        for plugin, provider in self.providers.items():
            for kind, records in self._records[plugin].items():
                for record in records:
                    reg = Registered(record, provider)
                    if record.name in ambiguous[kind]:
                        ambiguous[kind][record.name].append(reg)
                    elif record.name in out[kind]:
                        ambiguous[kind][record.name] = [out[kind].pop(record.name), reg]
                    else:
                        out[kind][record.name] = reg
        for kind, names in ambiguous.items():
            for name, regs in names.items():
                first = regs[0].provider
                for reg in regs[1:]:
                    self._quarantine(
                        reg.provider,
                        f"registers {kind} {name!r}, which {first} registers too: the name is "
                        f"ambiguous and recipes cannot use it",
                        f"switch one of them off: {disable_hint(reg.provider.plugin)} "
                        f"or {disable_hint(first.plugin)}",
                        quarantined=False,
                    )
        self._types, self._ambiguous = out, ambiguous
        return out


def _check_names(module: object) -> tuple[str, str] | None:
    """(what, hint) for a ``dpc_*`` function that is no hook, or a hook without
    ``@hookimpl`` — mistakes an author would otherwise never see (pluggy ignores
    both); None if there is none."""
    hooks = set(_hook_names())
    for name in dir(module):
        obj = getattr(module, name, None)
        if not name.startswith("dpc_") or not callable(obj) or isinstance(obj, type):
            continue
        opts = getattr(obj, f"{PROJECT}_impl", None)
        if name not in hooks and (opts or {}).get("specname") not in hooks:
            close = difflib.get_close_matches(name, sorted(hooks), n=1)
            maybe = f"did you mean {close[0]}? " if close else ""
            return (
                f"unknown hook {name!r}",
                f"{maybe}hooks are {', '.join(sorted(hooks))}; see docs/hooks.md",
            )
        if opts is None:
            return (
                f"{name} is not marked as a hook implementation",
                "decorate it with @dpc.plugin.hookimpl",
            )
    return None


def _add_origin(exc: DpcError, origin: str) -> None:
    """Append ``(origin)`` to a DpcError's message (and an AbortError's reason)."""
    exc.message = f"{exc.message} ({origin})"
    exc.args = (exc.message, *exc.args[1:])
    if hasattr(exc, "reason"):
        exc.reason = exc.message


def _short(value: object, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _hook_names() -> list[str]:
    return sorted(n for n in dir(hookspecs) if n.startswith("dpc_"))


def _disabled_names() -> list[str]:
    return [n.strip() for n in os.environ.get("DPC_DISABLED_PLUGINS", "").split(",") if n.strip()]


def disable_hint(plugin: str, disabled: Iterable[str] | None = None) -> str:
    """``DPC_DISABLED_PLUGINS=...`` that switches ``plugin`` off, keeping those already off."""
    names = [n for n in (_disabled_names() if disabled is None else disabled) if n != plugin]
    return f"DPC_DISABLED_PLUGINS={','.join([*names, plugin])}"


def load_manager() -> PluginManager:
    """A plugin manager with every plugin of the ``dpc`` entry-point group loaded
    (:meth:`PluginManager.load_entrypoints`). There is no process-wide manager: the
    command line makes one per command and hands it to what needs it (the loader,
    the job); tests make their own."""
    manager = PluginManager()
    manager.load_entrypoints()
    return manager
