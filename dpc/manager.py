"""Plugin discovery and the registry of device types.

Plugins are found through the ``dpc`` entry-point group; dpc's built-ins are
declared there too, so they load exactly like third-party plugins. The manager is
strict: unknown ``dpc_*`` hook names fail (pluggy ``check_pending``), a device
name registered twice is an error naming both providers, and
``DPC_DISABLED_PLUGINS`` (comma-separated entry-point names) skips plugins.
``DPC_PLUGIN_AUTOLOAD=0`` loads only dpc's own built-ins (used by the test suite).
"""

from __future__ import annotations

import difflib
import importlib
import os
from dataclasses import dataclass
from importlib import metadata
from types import ModuleType
from typing import Any

import pluggy

from dpc import hookspecs
from dpc.errors import PluginError
from dpc.plugin import PROJECT, ControllerType, DeviceType, RegistrarType, RobotType, TrackerType

ENTRY_POINT_GROUP = "dpc"
KINDS: dict[str, tuple[str, type[DeviceType]]] = {
    "tracker": ("dpc_trackers", TrackerType),
    "robot": ("dpc_robots", RobotType),
    "controller": ("dpc_controllers", ControllerType),
    "registrar": ("dpc_registrars", RegistrarType),
}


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
    """A device type and the plugin that provided it."""

    type: DeviceType
    provider: Provider


class PluginManager:
    """dpc's plugin manager: loads plugins and resolves device types by kind and name."""

    def __init__(self) -> None:
        self.pm = pluggy.PluginManager(PROJECT)
        self.pm.add_hookspecs(hookspecs)
        self.providers: dict[str, Provider] = {}
        self.disabled: list[str] = []
        self._types: dict[str, dict[str, Registered]] | None = None

    @property
    def hook(self) -> Any:
        return self.pm.hook

    # -- loading -------------------------------------------------------------

    def register(self, module: ModuleType | object, provider: Provider) -> None:
        """Register a plugin object (normally a module) and validate its hooks."""
        if provider.plugin in self.providers:
            other = self.providers[provider.plugin]
            raise PluginError(
                f"plugin name {provider.plugin!r} is provided twice: by {other} and by {provider}",
                hint="uninstall one of the two distributions or rename its entry point",
            )
        self._check_names(module, provider)
        try:
            self.pm.register(module, name=provider.plugin)
            self.pm.check_pending()
        except pluggy.PluginValidationError as exc:
            self.pm.unregister(name=provider.plugin)
            raise PluginError(
                f"plugin {provider}: {exc}",
                hint=f"hooks are {', '.join(sorted(_hook_names()))}; see dpc.hookspecs",
            ) from None
        self.providers[provider.plugin] = provider
        self._types = None

    def _check_names(self, module: object, provider: Provider) -> None:
        """A ``dpc_*`` function that is no hook, or a hook without ``@hookimpl``, is a
        mistake an author would otherwise never see (pluggy ignores both)."""
        hooks = set(_hook_names())
        for name in dir(module):
            obj = getattr(module, name, None)
            if not name.startswith("dpc_") or not callable(obj) or isinstance(obj, type):
                continue
            marked = getattr(obj, f"{PROJECT}_impl", None) is not None
            if name not in hooks:
                close = difflib.get_close_matches(name, sorted(hooks), n=1)
                maybe = f"did you mean {close[0]}? " if close else ""
                raise PluginError(
                    f"plugin {provider}: unknown hook {name!r}",
                    hint=f"{maybe}hooks are {', '.join(sorted(hooks))}; see dpc.hookspecs",
                )
            if not marked:
                raise PluginError(
                    f"plugin {provider}: {name} is not marked as a hook implementation",
                    hint="decorate it with @dpc.plugin.hookimpl",
                )

    def load_entrypoints(self) -> None:
        """Load every plugin of the ``dpc`` entry-point group, honouring
        ``DPC_DISABLED_PLUGINS`` and ``DPC_PLUGIN_AUTOLOAD``."""
        disabled = {
            n.strip() for n in os.environ.get("DPC_DISABLED_PLUGINS", "").split(",") if n.strip()
        }
        autoload = os.environ.get("DPC_PLUGIN_AUTOLOAD", "1").strip().lower() not in {
            "0",
            "false",
            "no",
        }
        for ep in sorted(metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
            dist = ep.dist.name if ep.dist is not None else "?"
            version = ep.dist.version if ep.dist is not None else "?"
            if ep.name in disabled:
                self.disabled.append(ep.name)
                continue
            if not autoload and dist != "dpc":
                self.disabled.append(ep.name)
                continue
            try:
                module = ep.load()
            except Exception as exc:  # a broken third-party plugin must name itself
                raise PluginError(
                    f"plugin {ep.name!r} from {dist} {version}: cannot import {ep.value!r}: "
                    f"{type(exc).__name__}: {exc}",
                    hint=f"fix or uninstall it, or set DPC_DISABLED_PLUGINS={ep.name}",
                ) from None
            self.register(module, Provider(ep.name, dist, version, ep.value))

    def load_module(self, module_name: str, plugin: str | None = None) -> None:
        """Register a module by import path (tests and ad-hoc plugins)."""
        module = importlib.import_module(module_name)
        self.register(module, Provider(plugin or module_name, "(local)", "", module_name))

    # -- device types ------------------------------------------------------------

    def types(self, kind: str) -> dict[str, Registered]:
        """All registered device types of ``kind`` ("tracker", "robot", ...), by name."""
        if self._types is None:
            self._types = self._collect()
        return self._types[kind]

    def get(self, kind: str, name: str) -> Registered:
        """The device type ``name`` of ``kind``; PluginError with close matches if unknown."""
        known = self.types(kind)
        if name in known:
            return known[name]
        close = difflib.get_close_matches(name, list(known), n=3)
        hint = (
            f"did you mean {' or '.join(repr(c) for c in close)}?"
            if close
            else (
                f"installed {kind}s: {', '.join(sorted(known)) or 'none'}; `dpc plugins` lists them"
            )
        )
        raise PluginError(f"unknown {kind} plugin {name!r}", hint=hint)

    def _collect(self) -> dict[str, dict[str, Registered]]:
        out: dict[str, dict[str, Registered]] = {kind: {} for kind in KINDS}
        for kind, (hook_name, record_type) in KINDS.items():
            caller = getattr(self.pm.hook, hook_name)
            for impl in caller.get_hookimpls():
                provider = self.providers.get(impl.plugin_name) or Provider(
                    impl.plugin_name, "?", "?", "?"
                )
                try:
                    records = impl.function()
                except Exception as exc:
                    raise PluginError(
                        f"plugin {provider}: hook {hook_name} raised {type(exc).__name__}: {exc}"
                    ) from None
                for record in records or []:
                    if not isinstance(record, record_type):
                        raise PluginError(
                            f"plugin {provider}: {hook_name} returned {type(record).__name__}, "
                            f"expected {record_type.__name__}"
                        )
                    if record.name in out[kind]:
                        first = out[kind][record.name].provider
                        raise PluginError(
                            f"{kind} {record.name!r} is registered twice: by {first} and by {provider}",
                            hint=f"disable one with DPC_DISABLED_PLUGINS={provider.plugin}",
                        )
                    out[kind][record.name] = Registered(record, provider)
        return out


def _hook_names() -> list[str]:
    return [n for n in dir(hookspecs) if n.startswith("dpc_")]


_MANAGER: PluginManager | None = None


def get_manager(refresh: bool = False) -> PluginManager:
    """The process-wide plugin manager, loaded from entry points on first use."""
    global _MANAGER
    if _MANAGER is None or refresh:
        manager = PluginManager()
        manager.load_entrypoints()
        _MANAGER = manager
    return _MANAGER
