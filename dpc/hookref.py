"""The hook reference (``docs/hooks.md``), generated from :mod:`dpc.hookspecs` so it
cannot drift: every hook with its signature, its pluggy spec options and when it
is called. ``dpc plugins --hooks-markdown`` prints it; a test checks that the
committed file is current and describes every hook."""

from __future__ import annotations

import inspect
import re
from typing import Any

import pluggy

from dpc import hookspecs
from dpc.plugin import PROJECT

_HEADER = """# Hook reference

Generated from `dpc/hookspecs.py` by `dpc plugins --hooks-markdown`; do not edit by
hand. A plugin implements a hook by defining a function of the hook's name, taking
any subset of its parameters (by name), decorated with `dpc.plugin.hookimpl`; the
module is registered through the `dpc` entry-point group (see
[the quickstart](plugins/quickstart.md)). A `dpc_*` function that is no hook, or a
hook without `@hookimpl`, keeps the plugin from loading (it is listed under problems
by `dpc plugins`), so a misspelled name never goes unnoticed.

"Spec options" are the options of the hook's pluggy specification (`firstresult`:
the first non-None result ends the call; `historic`: late registrations are
called too). Implementations may use pluggy's `tryfirst` / `trylast` to order
themselves; registration and command-line hooks are called plugin by plugin, so
hook wrappers are not supported there.

See also: [the recipe reference](recipes.md), [the configs of the built-in
plugins](plugins/README.md), [testing a plugin](plugin-testing.md).
"""

SPEC_OPTIONS = ("firstresult", "historic", "warn_on_impl", "warn_on_impl_args")
"""The pluggy spec options the reference shows, in this order."""


def hook_specs() -> dict[str, pluggy.HookspecOpts]:
    """Every hook of :mod:`dpc.hookspecs`, by name, with its pluggy spec options."""
    out: dict[str, Any] = {}
    for name, func in inspect.getmembers(hookspecs, inspect.isfunction):
        opts = getattr(func, f"{PROJECT}_spec", None)
        if name.startswith("dpc_") and opts is not None:
            out[name] = opts
    return out


def signature_line(name: str) -> str:
    """``def name(params) -> result`` of a hook, as its spec declares it (annotations
    as written: the module uses postponed evaluation)."""
    sig = inspect.signature(getattr(hookspecs, name))
    params = ", ".join(_parameter(p) for p in sig.parameters.values())
    result = (
        "" if sig.return_annotation is sig.empty else f" -> {_annotation(sig.return_annotation)}"
    )
    return f"def {name}({params}){result}"


def _parameter(p: inspect.Parameter) -> str:
    text = {p.VAR_POSITIONAL: "*", p.VAR_KEYWORD: "**"}.get(p.kind, "") + p.name
    if p.annotation is not p.empty:
        text += f": {_annotation(p.annotation)}"
    if p.default is not p.empty:
        text += f" = {p.default!r}" if p.annotation is not p.empty else f"={p.default!r}"
    return text


def _annotation(value: Any) -> str:
    return value if isinstance(value, str) else inspect.formatannotation(value)


def options_line(opts: pluggy.HookspecOpts) -> str:
    """The spec options as ``name=value`` pairs in :data:`SPEC_OPTIONS` order."""
    return ", ".join(f"`{key}={opts.get(key)!r}`" for key in SPEC_OPTIONS)


def _markdown(doc: str) -> str:
    """A reST-flavoured docstring as Markdown: roles and literals become code,
    ``:param x:`` fields a list, ``:return:`` a Returns line."""
    text = inspect.cleandoc(doc)
    text = re.sub(r":(?:class|func|meth|mod|data|attr|exc):`~?([^`]+)`", r"`\1`", text)
    text = text.replace("``", "`")
    out: list[str] = []
    for line in text.splitlines():
        field = re.match(r":param (\w+):\s*(.*)", line)
        if field:
            out.append(f"- `{field.group(1)}`: {field.group(2)}")
        elif line.startswith(":return:"):
            out.append(f"- returns: {line[len(':return:') :].strip()}")
        elif line.startswith("    ") and out and out[-1].startswith("- "):
            out[-1] += " " + line.strip()
        else:
            out.append(line)
    return "\n".join(out).strip()


def hooks_reference_markdown() -> str:
    """The hook reference as Markdown."""
    specs = hook_specs()
    placed = [name for phase in hookspecs.PHASES for name in phase.hooks]
    missing = sorted(set(specs) - set(placed))
    if missing or len(placed) != len(set(placed)) or set(placed) - set(specs):
        raise ValueError(
            f"dpc.hookspecs.PHASES must name every hook exactly once (missing: {missing}, "
            f"named: {placed})"
        )
    out = [_HEADER, "| hook | phase | parameters | returns |", "|---|---|---|---|"]
    for phase in hookspecs.PHASES:
        for name in phase.hooks:
            sig = inspect.signature(getattr(hookspecs, name))
            params = ", ".join(f"`{p}`" for p in sig.parameters) or "—"
            out.append(
                f"| [`{name}`](#{name}) | {phase.title} | {params} | `{sig.return_annotation}` |"
            )
    for phase in hookspecs.PHASES:
        out.append(f"\n## {phase.title}\n")
        out.append(f"**When:** {phase.when}\n")
        out.append(f"**If one raises:** {phase.on_error}")
        for name in phase.hooks:
            out.append(f"\n### {name}\n")
            out.append(f"```python\n@hookimpl\n{signature_line(name)}: ...\n```\n")
            out.append(f"Spec options: {options_line(specs[name])}\n")
            out.append(_markdown(getattr(hookspecs, name).__doc__ or ""))
    out.append("")
    return "\n".join(out)
