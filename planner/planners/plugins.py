"""Planners of other distributions: the ``costaware.planners`` entry points, loaded on first use.

A distribution declares one entry point per planner; the entry point's name is the planner's name and its
object is the planner class, decorated with :func:`planner.planners.register` under that same name::

    [project.entry-points."costaware.planners"]
    my-planner = "my_package.planner:MyPlanner"

Loading is lazy and by name: a built-in name never reads the entry points; an unknown name loads only the
entry point of that name (so a worker process of a sweep imports only the plug-in it runs); listing the
planners (:func:`planner.planners.planner_names`) loads them all. A plug-in that cannot be used (its
import fails, its name is a built-in's or another plug-in's, its object is not a registered planner class
or breaks what the registry can check without running it) is left out: asking for it by name gives its
one-line problem (:func:`planner.planners.base.planner_problem`, a usage error in the CLI), and listing
the planners warns once per process with that line (:class:`PluginWarning`), so a broken plug-in never
stops a command that does not use it.
"""

from __future__ import annotations

import dataclasses
import inspect
import warnings
from typing import Any

from planner.planners.registry import BUDGET_USES, REGISTRY

__all__ = ["GROUP", "PluginWarning", "known_names", "load_all", "load_plugin", "plugin_origin", "static_problem"]

GROUP = "costaware.planners"

# The names registered by the package itself (set by planner.planners once its modules are imported): no
# plug-in may take one.
BUILTIN: frozenset[str] = frozenset()

# Entry point name -> None (loaded and registered) or the one-line problem; filled as plug-ins are loaded.
_LOADED: dict[str, str | None] = {}
_WARNED: set[str] = set()
_ORIGIN: dict[str, str] = {}  # planner name -> "distribution version" of a loaded plug-in
_ENTRY_POINTS: list[Any] | None = None


class PluginWarning(UserWarning):
    """A plug-in planner that cannot be used, left out of the listing; the message is one line."""


def _entry_points() -> list[Any]:
    """The group's entry points in this environment, read once per process."""
    global _ENTRY_POINTS
    if _ENTRY_POINTS is None:
        from importlib.metadata import entry_points

        _ENTRY_POINTS = sorted(entry_points(group=GROUP), key=lambda ep: (ep.name, _dist(ep)))
    return _ENTRY_POINTS


def _dist(ep: Any) -> str:
    dist = getattr(ep, "dist", None)
    return f"{dist.name} {dist.version}" if dist is not None else "an unknown distribution"


def _label(ep: Any) -> str:
    """How a message names a plug-in: its planner name, the entry point and its distribution."""
    return f"plug-in planner {ep.name!r} (entry point {ep.name} = {ep.value} of distribution {_dist(ep)})"


def _first_line(exc: BaseException) -> str:
    text = (str(exc).splitlines() or [""])[0]
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def static_problem(name: str, obj: Any) -> str | None:
    """What the registry can tell is wrong with the object an entry point ``name`` names, without running
    it: a registered planner class under that name, a frozen parameter dataclass whose every field has a
    default, a ``plan(scenario, rng, budget=None)`` method, a known ``budget_use``."""
    if inspect.ismodule(obj):
        return f"names the module {obj.__name__}, not a planner class (write module:Class)"
    if not inspect.isclass(obj):
        return f"names {getattr(obj, '__qualname__', type(obj).__name__)}, not a planner class"
    entry = REGISTRY.get(name)
    if entry is None or entry[0] is not obj:
        taken = [n for n, (cls, _) in REGISTRY.items() if cls is obj]
        if taken:
            return f"the class registers as {taken[0]!r}, not as its entry point's name {name!r}"
        return f"{obj.__qualname__} is not registered: decorate it with @planner.planners.register({name!r}, Params)"
    params_cls = entry[1]
    if not (dataclasses.is_dataclass(params_cls) and isinstance(params_cls, type)):
        return f"its parameter class {params_cls!r} is not a dataclass"
    if not params_cls.__dataclass_params__.frozen:  # type: ignore[attr-defined]
        return f"its parameter class {params_cls.__qualname__} is not frozen (@dataclass(frozen=True))"
    no_default = [
        f.name
        for f in dataclasses.fields(params_cls)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]
    if no_default:
        return f"parameter {no_default[0]} of {params_cls.__qualname__} has no default"
    plan = getattr(obj, "plan", None)
    if not callable(plan):
        return f"{obj.__qualname__} has no plan method"
    try:
        inspect.signature(plan).bind(None, "scenario", "rng", "budget")
    except TypeError:
        return f"{obj.__qualname__}.plan does not take (scenario, rng, budget=None)"
    except ValueError:  # no signature to read (a builtin): left to the run
        pass
    use = getattr(obj, "budget_use", "schedules")
    if use not in BUDGET_USES:
        return f"budget_use must be one of {', '.join(BUDGET_USES)}, got {use!r}"
    unavailable = getattr(obj, "unavailable", None)
    if unavailable is not None and not callable(unavailable):
        return "unavailable is not a class method"
    return None


def _load(ep: Any, clashing: bool) -> str | None:
    """Import and check one entry point; its problem line, or None when it is registered."""
    if ep.name in BUILTIN:
        return f"{_label(ep)}: the name is a built-in planner's; rename the entry point and the planner"
    if clashing:
        others = ", ".join(_dist(o) for o in _entry_points() if o.name == ep.name and o is not ep)
        return f"{_label(ep)}: the name is also declared by {others}; uninstall one of them"
    before = dict(REGISTRY)
    try:
        obj = ep.load()
    except Exception as exc:  # an import error, an error raised at import, a missing attribute
        for n in set(REGISTRY) - set(before):  # what the failed import registered is not usable
            del REGISTRY[n]
        what = f"cannot import {ep.module}" if not isinstance(exc, AttributeError) else f"cannot load {ep.value}"
        return f"{_label(ep)}: {what}: {_first_line(exc)}"
    problem = static_problem(ep.name, obj)
    if problem is not None:
        if ep.name not in before:  # the module's other planners stay, for their own entry points
            REGISTRY.pop(ep.name, None)
        return f"{_label(ep)}: {problem}"
    _ORIGIN[ep.name] = _dist(ep)
    return None


def load_plugin(name: str) -> str | None:
    """Load the plug-in planner ``name`` if an entry point declares it (once per process). None when it is
    registered (or ``name`` is not a plug-in's: the registry then says it is unknown); else its problem."""
    if name in _LOADED:
        return _LOADED[name]
    eps = [ep for ep in _entry_points() if ep.name == name]
    if not eps:
        return None
    problem = _load(eps[0], clashing=len(eps) > 1)
    _LOADED[name] = problem
    return problem


def load_all() -> dict[str, str]:
    """Load every plug-in planner; the problems of those that cannot be used, by name. Each problem is also
    warned (:class:`PluginWarning`) once per process."""
    problems = {}
    for ep in _entry_points():
        problem = load_plugin(ep.name)
        if problem is not None:
            problems[ep.name] = problem
            if ep.name not in _WARNED:
                _WARNED.add(ep.name)
                warnings.warn(f"{problem}; left out", PluginWarning, stacklevel=3)
    return problems


def known_names() -> list[str]:
    """The registered names, then the plug-ins' not yet loaded (without importing them), for a message."""
    names = [n for n in REGISTRY if _LOADED.get(n) is None]
    for ep in _entry_points():
        if ep.name not in names and _LOADED.get(ep.name) is None:
            names.append(ep.name)
    return names


def plugin_origin(name: str) -> str | None:
    """The distribution and version of the loaded plug-in planner ``name``; None for a built-in."""
    return _ORIGIN.get(name)
