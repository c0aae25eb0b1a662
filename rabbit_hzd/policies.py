"""Learned policies as plug-ins: how the CLI, the demo and the sweeps find a trained policy.

The RL-enhanced controller u = u_IO + alpha(x) v + beta(x) takes its learned terms from a
``hold`` callable (``Simulator.run(hold=...)``, ``walk(..., hold=...)``); the library never
needs to know who trained it.  Only the command line (``--controller rl --policy NAME``), the
demo and the robustness sweeps look a policy up *by name*, and they do it through a
**policy source**: an object registered under the entry-point group
:data:`ENTRY_POINT_GROUP` by the package that owns the policies.  This package's :mod:`rl`
registers the source ``rl`` (``pyproject.toml``), so layers still run one way: :mod:`rl`
imports :mod:`rabbit_hzd`, never the reverse.

A source may also be named by an import path ``"module:attribute"`` (an attribute that is a
:class:`PolicySource`, a function returning one, or -- the older form -- a plain
``load(name) -> policy`` function such as ``"rl.policy:load_policy"``).

A loaded policy provides ``hold(t, x) -> [vec(alpha) (16), beta (4)]``, ``epsilon`` [s],
``agent_period`` [s], ``gait`` (a gait name) and ``name``.
"""
from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any, Callable

__all__ = ["ENTRY_POINT_GROUP", "DEFAULT_SOURCE", "PolicySource", "PolicySourceError",
           "installed_sources", "policy_source", "source_path", "load_policy"]

ENTRY_POINT_GROUP = "rabbit_hzd.policy_sources"
"""Entry-point group under which packages register their policy sources."""

DEFAULT_SOURCE = "rl"
"""The source used when none is named: the policies shipped with :mod:`rl`."""


class PolicySourceError(LookupError):
    """No policy source of that name is installed, or it does not provide a policy source."""


@dataclass(frozen=True)
class PolicySource:
    """Where trained policies come from: a loader and the names it ships."""

    name: str
    """Name of the source (the entry-point name, e.g. 'rl')."""
    load: Callable[[str], Any]
    """Load a policy by shipped name or file path."""
    available: Callable[[], list[str]]
    """Names of the policies the source ships."""
    errors: tuple[type[BaseException], ...] = ()
    """Exceptions of :attr:`load` that mean a bad name or file (reported, not raised as bugs)."""


def installed_sources() -> list[str]:
    """Names of the policy sources registered under :data:`ENTRY_POINT_GROUP`, sorted."""
    return sorted({ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)})


def _as_source(obj: Any, name: str) -> PolicySource:
    if isinstance(obj, PolicySource):
        return obj
    if callable(obj):
        try:
            required = [p for p in inspect.signature(obj).parameters.values()
                        if p.default is p.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
        except (TypeError, ValueError):
            required = [None]
        if not required:  # a factory returning the source
            made = obj()
            if isinstance(made, PolicySource):
                return made
            raise PolicySourceError(f"policy source {name!r} returned a {type(made).__name__}, "
                                    "not a PolicySource")
        # a plain load(name) function: the older "module:function" form
        return PolicySource(name=name, load=obj, available=lambda: [], errors=(ValueError, OSError))
    raise PolicySourceError(f"policy source {name!r} is a {type(obj).__name__}, not a PolicySource "
                            "or a function returning one")


def policy_source(name: str = DEFAULT_SOURCE) -> PolicySource:
    """The policy source ``name``: an installed entry point, or an import path ``module:attr``.

    Raises
    ------
    PolicySourceError
        If it is not installed (the message lists what is, and the fix).
    """
    if ":" in name:
        module, _, attr = name.partition(":")
        try:
            obj = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise PolicySourceError(f"policy source {name!r}: {exc}") from None
        return _as_source(obj, name)
    found = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
    if not found:
        have = ", ".join(installed_sources()) or "none"
        raise PolicySourceError(
            f"no policy source {name!r} is installed (installed: {have}); install the package "
            f"that registers it under the entry-point group {ENTRY_POINT_GROUP!r} (for 'rl': "
            "`pip install -e .` in this repository), or name one as 'module:attribute'")
    return _as_source(found[0].load(), name)


def source_path(name: str = DEFAULT_SOURCE) -> str:
    """The import path ``module:attribute`` of a policy source (``name`` itself if it is one).

    Worker processes that may lack the package metadata (a Ray ``runtime_env``, a bare
    ``PYTHONPATH`` checkout) get this path instead of the entry-point name.

    Raises
    ------
    PolicySourceError
        If no source ``name`` is installed.
    """
    if ":" in name:
        return name
    found = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
    if not found:
        policy_source(name)  # raises with the list of installed sources and the fix
    return found[0].value


def load_policy(name: str, source: str = DEFAULT_SOURCE) -> Any:
    """Load the policy ``name`` (a shipped name or a file) from the policy source ``source``."""
    return policy_source(source).load(name)
