"""Plug-in controllers: anyone's control law through ``run``, ``sweep``, ``tune`` and ``reproduce``.

The contract, in one place (docs and ``examples/`` follow it):

- **A spec** names the controller: ``module.path:NAME`` (``NAME`` may be dotted, an attribute
  path inside the module; given on the command line, the working folder is importable, as
  ``python -m`` makes it), or a name an installed package registers under the entry-point group
  ``ipmj.controllers`` (installed distributions only). The five families
  (``ipmj.gains.sets.FAMILIES``) are not specs.
- **NAME** is a class or a factory, called with keyword-only arguments and returning a
  ``Controller`` (``ipmj.controllers.base``: ``name``, ``signal_names``, ``reset()``,
  ``__call__(t, state, reference) -> force`` and ``signals()``)::

      NAME(*, task, configuration, params, control_period, gains, force_limit)

  ``task``: ``position``, ``velocity`` or ``balance`` (``ipmj.problem.tasks.TASKS``; the reference
  is the cart position in m, or its velocity in m/s); ``configuration``: ``upright`` or
  ``hanging``; ``params``: the nominal ``ipmj.plant.parameters.CartPoleParams`` to design on (``M``, ``m``
  kg, ``l`` m, ``g`` m/s^2: Table I, also when the plant runs a parameter variation, as ipmj's
  own controllers are designed); ``control_period``: s between two calls (0.001); ``gains``:
  a mapping of the controller's parameters by name (empty: its defaults); ``force_limit``: the
  plant's actuator limit, N (``inf``: none), for a law that plans with it. A factory that
  does not accept one of these keywords is called without it. The force is in N, positive
  along the rail's +x; the state is measured ``[theta, theta_dot, x, x_dot]`` (rad, rad/s, m,
  m/s), theta the configuration's angle (``ipmj.plant.equations``): 0 at its equilibrium, upright
  positive towards +x, hanging positive moving the bob towards -x (the paper's convention).
- **A compiled step** (optional: without one a plug-in runs on the Python engine, with a
  one-line note, ``ipmj.loop.simulation.PythonEngineFallback``): the controller's attributes
  ``compiled_step``, a ``numba.njit`` function ``step(parameters, memory, state, t,
  reference, signals) -> force`` on float64 arrays of shapes (P,), (S,), (4,) and
  (len(signal_names),) (``t`` in s, the force in N; it advances ``memory`` and writes
  ``signals``, allocates nothing and raises nothing), and ``parameters`` and ``memory``, the
  1-D arrays it is called with (``memory`` as ``reset()`` leaves it; the engine runs on a
  copy). The native engine calls it from MuJoCo's control callback once per tick, as ipmj's
  own twins (``ipmj.loop.native.steps``). The first build of a spec for a task and configuration in
  a process runs both engines for ``ipmj.runs.scenario.STEP_CHECK_SECONDS`` and refuses the spec
  (one line) unless they agree to 1e-12.
- **Tunable parameters** (for ``ipmj tune``): ``NAME.tunable_parameters``, a sequence of
  :class:`Tunable` (or mappings with its fields), or a function returning one, called with the
  keywords ``task`` and ``configuration`` it accepts. The search, cost, actuator limit and
  convergence rule are the built-in families' (``ipmj.tuning``).

``load(spec)`` imports and checks a spec (``PluginError``, one line naming the spec and what is
wrong); ``build(spec, ...)`` calls it and checks what it returns. A spec read from a file (a
log's, for ``replay``) is code the file names: ``load(spec, from_file=True)`` refuses a
``module.path:NAME`` (the user names it on the command line instead) and imports a registered
name's installed module without the working folder on the path.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import importlib
import importlib.metadata
import inspect
import math
import os
import re
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

from ipmj.gains.records import FAMILIES

__all__ = ["ENTRY_POINT_GROUP", "KEYWORDS", "SCALES", "PluginError", "Tunable", "Plugin", "is_plugin", "registered", "load", "with_defaults",
           "build", "tunable_parameters", "check_gains", "spec_stem", "versions"]

#: The entry-point group an installed package registers its controllers under.
ENTRY_POINT_GROUP = "ipmj.controllers"
#: The keyword arguments a plug-in is called with (those it accepts).
KEYWORDS = ("task", "configuration", "params", "control_period", "gains", "force_limit")
#: How a tunable parameter is searched: ``log`` (bounds > 0, the built-in gains' way) or ``linear``.
SCALES = ("log", "linear")
#: Methods and attributes a controller must have (``ipmj.controllers.base.Controller``).
_CONTRACT = ("name", "signal_names", "reset", "__call__", "signals")
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class PluginError(ValueError):
    """A spec that cannot be used: its message is one line naming the spec and what is wrong."""


@dataclasses.dataclass(frozen=True)
class Tunable:
    """One parameter ``ipmj tune`` searches.

    Attributes:
        name: the key in ``gains`` (an identifier).
        lower, upper: bounds, in the parameter's unit; ``lower > 0`` on the ``log`` scale.
        scale: ``log`` or ``linear``: searched on the logarithm of the value or on the value.
        default: the value without tuning, and the search's initial guess (default: the
            middle of the bounds on the parameter's scale).
        integer: a whole number (a horizon, a count of ticks): the search rounds the value
            its coordinate maps to; bounds and default must then be whole numbers.
    """

    name: str
    lower: float
    upper: float
    scale: str = "log"
    default: float | None = None
    integer: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _IDENTIFIER.fullmatch(self.name):
            raise ValueError(f"a tunable parameter's name must be an identifier, got {self.name!r}")
        for field in ("lower", "upper"):
            v = getattr(self, field)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{self.name}: {field} must be a finite number, got {v!r}")
        if self.scale not in SCALES:
            raise ValueError(f"{self.name}: scale must be one of {', '.join(SCALES)}, got {self.scale!r}")
        if not self.lower < self.upper:
            raise ValueError(f"{self.name}: needs lower < upper, got {self.lower!r}, {self.upper!r}")
        if self.scale == "log" and self.lower <= 0:
            raise ValueError(f"{self.name}: a log scale needs lower > 0, got {self.lower!r}")
        default = self.default
        if default is None:
            default = (math.sqrt(self.lower * self.upper) if self.scale == "log"
                       else 0.5 * (self.lower + self.upper))
        if isinstance(default, bool) or not isinstance(default, (int, float)) or not self.lower <= default <= self.upper:
            raise ValueError(f"{self.name}: default must be a number from {self.lower!r} to {self.upper!r}, "
                             f"got {self.default!r}")
        if not isinstance(self.integer, bool):
            raise ValueError(f"{self.name}: integer must be True or False, got {self.integer!r}")
        if self.integer:
            if self.default is None:
                default = float(round(default))
            whole = {"lower": self.lower, "upper": self.upper, "default": default}
            bad = [f"{k} {v!r}" for k, v in whole.items() if not float(v).is_integer()]
            if bad:
                raise ValueError(f"{self.name}: an integer parameter needs whole-number bounds and default, "
                                 f"got {', '.join(bad)}")
        object.__setattr__(self, "lower", float(self.lower))
        object.__setattr__(self, "upper", float(self.upper))
        object.__setattr__(self, "default", float(default))


@dataclasses.dataclass(frozen=True)
class Plugin:
    """A loaded spec: the object it names, and the keywords that object accepts."""

    spec: str
    target: Callable[..., Any]
    keywords: tuple[str, ...]
    module: str


def is_plugin(controller: str) -> bool:
    """Whether ``controller`` is a spec rather than one of the five families."""
    return isinstance(controller, str) and controller not in FAMILIES


def _accepted(fn: Callable[..., Any], names: Sequence[str]) -> tuple[str, ...]:
    """Which of ``names`` ``fn`` takes as keywords (all of them where it takes ``**kwargs``)."""
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return tuple(names)
    ps = sig.parameters.values()
    if any(p.kind is p.VAR_KEYWORD for p in ps):
        return tuple(names)
    ok = {p.name for p in ps if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}
    return tuple(n for n in names if n in ok)


def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    """The entry points of ``ENTRY_POINT_GROUP`` by name, from installed distributions only: a
    ``*.dist-info`` in the working folder (on the path under ``python -m``) is not looked at."""
    with _without_working_folder():
        return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def registered() -> tuple[str, ...]:
    """The names installed packages register under ``ENTRY_POINT_GROUP``."""
    return tuple(sorted(_entry_points()))


@contextlib.contextmanager
def _without_working_folder() -> Iterator[None]:
    """``sys.path`` without the working folder (``""``, ``"."`` or its path) while it runs, so
    that a module a file names is found among installed code only, never in that folder."""
    cwd = os.path.realpath(os.getcwd())
    saved = list(sys.path)
    sys.path[:] = [p for p in saved if not (isinstance(p, str) and os.path.realpath(p or ".") == cwd)]
    try:
        yield
    finally:
        sys.path[:] = saved


def _import(spec: str, *, from_file: bool = False) -> tuple[Any, str]:
    """The object ``spec`` names and the module it comes from, or ``PluginError``. With
    ``from_file`` (a spec read from a log) a ``module.path:NAME`` is refused before any import,
    and a registered name is imported without the working folder on the path."""
    if not isinstance(spec, str) or not spec.strip():
        raise PluginError(f"a controller spec must be module.path:NAME or a registered name, got {spec!r}")
    if ":" in spec:
        module_name, _, attr = spec.partition(":")
        if not module_name or not attr or not all(_IDENTIFIER.fullmatch(p) for p in module_name.split(".")) \
                or not all(_IDENTIFIER.fullmatch(p) for p in attr.split(".")):
            raise PluginError(f"controller spec {spec!r}: expected module.path:NAME (dotted identifiers)")
        if from_file:
            raise PluginError(f"controller spec {spec!r} comes from a file and names code to import: it is "
                              f"imported only when named on the command line (--controller {spec})")
        cwd = os.getcwd()
        if cwd not in sys.path and "" not in sys.path:
            sys.path.append(cwd)  # the working folder is importable (last: it shadows nothing installed)
        try:
            module = importlib.import_module(module_name)
        except Exception as exc:
            raise PluginError(f"controller spec {spec!r}: module {module_name} does not import "
                              f"({type(exc).__name__}: {_first_line(exc)})") from None
        target: Any = module
        for part in attr.split("."):
            try:
                target = getattr(target, part)
            except AttributeError:
                raise PluginError(f"controller spec {spec!r}: module {module_name} has no {attr}") from None
        return target, module_name
    names = _entry_points()
    if spec not in names:
        known = ", ".join(sorted(names)) or "none registered"
        raise PluginError(f"controller {spec!r} is neither one of {', '.join(FAMILIES)}, nor module.path:NAME, "
                          f"nor a name registered under the entry points {ENTRY_POINT_GROUP} ({known})")
    try:
        with _without_working_folder() if from_file else contextlib.nullcontext():
            target = names[spec].load()
    except Exception as exc:
        raise PluginError(f"controller {spec!r} (entry point {names[spec].value}) does not import "
                          f"({type(exc).__name__}: {_first_line(exc)})") from None
    return target, names[spec].module


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else ""


@functools.lru_cache(maxsize=64)
def load(spec: str, *, from_file: bool = False) -> Plugin:
    """The plug-in ``spec`` names, imported once per process; ``PluginError`` if it does not
    import, names nothing, is not callable or declares a malformed tunable space.
    ``from_file``: ``spec`` was read from a file, not given by the user (``_import``)."""
    target, module = _import(spec, from_file=from_file)
    if not callable(target):
        raise PluginError(f"controller spec {spec!r} names a {type(target).__name__}, not a class or factory")
    plugin = Plugin(spec, target, _accepted(target, KEYWORDS), module)
    for task in ("position", "velocity", "balance"):
        for configuration in ("upright", "hanging"):
            tunable_parameters(plugin, task=task, configuration=configuration)
    return plugin


def tunable_parameters(plugin: Plugin | str, *, task: str, configuration: str) -> tuple[Tunable, ...]:
    """The tunable parameters ``plugin`` declares for ``task`` and ``configuration`` (empty if it
    declares none); ``PluginError`` where the declaration is malformed."""
    if isinstance(plugin, str):
        plugin = load(plugin)
    declared = getattr(plugin.target, "tunable_parameters", ())
    if callable(declared):
        kwargs = {k: v for k, v in (("task", task), ("configuration", configuration))
                  if k in _accepted(declared, ("task", "configuration"))}
        try:
            declared = declared(**kwargs)
        except Exception as exc:
            raise PluginError(f"controller spec {plugin.spec!r}: tunable_parameters raised "
                              f"{type(exc).__name__}: {_first_line(exc)}") from None
    if isinstance(declared, (str, bytes, Mapping)) or not isinstance(declared, Sequence):
        raise PluginError(f"controller spec {plugin.spec!r}: tunable_parameters must be a sequence of "
                          f"ipmj.gains.plugins.Tunable, got {type(declared).__name__}")
    out = []
    for item in declared:
        try:
            if isinstance(item, Tunable):
                out.append(item)
            elif isinstance(item, Mapping):
                out.append(Tunable(**item))
            else:
                raise ValueError(f"expected ipmj.gains.plugins.Tunable or a mapping of its fields, got {item!r}")
        except (TypeError, ValueError) as exc:
            raise PluginError(f"controller spec {plugin.spec!r}: malformed tunable parameter: "
                              f"{_first_line(exc)}") from None
    names = [t.name for t in out]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise PluginError(f"controller spec {plugin.spec!r}: tunable parameter {dup!r} is declared twice")
    return tuple(out)


def with_defaults(name: str, defaults: Mapping[str, Any], gains: Mapping[str, Any]) -> dict[str, Any]:
    """``defaults`` updated by ``gains``, for a factory of ipmj's own plug-ins (``name``: its
    registered name, in the message); ``ValueError`` naming the first gain ``defaults`` lacks and
    the ones allowed."""
    unknown = sorted(set(gains) - set(defaults))
    if unknown:
        raise ValueError(f"{name}: unknown gain {unknown[0]!r}; allowed: {', '.join(defaults)}")
    return {**defaults, **gains}


def check_gains(spec: str, gains: Any, *, task: str, configuration: str) -> dict[str, float]:
    """``gains`` as a plain ``{name: float}``, or ``PluginError``: a mapping of finite numbers,
    and where the plug-in declares tunable parameters, only their names."""
    if gains is None:
        return {}
    if not isinstance(gains, Mapping):
        raise PluginError(f"controller spec {spec!r}: gains must be a mapping of parameter name to number, "
                          f"got {type(gains).__name__}")
    space = tunable_parameters(spec, task=task, configuration=configuration)
    known = {t.name: t for t in space}
    out: dict[str, float] = {}
    for name, value in gains.items():
        if space and name not in known:
            raise PluginError(f"controller spec {spec!r}: unknown gain {name!r}; its tunable parameters: "
                              f"{', '.join(sorted(known))}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise PluginError(f"controller spec {spec!r}: gain {name!r} must be a finite number, got {value!r}")
        if name in known and known[name].integer:
            if not float(value).is_integer():
                raise PluginError(f"controller spec {spec!r}: gain {name!r} must be a whole number, got {value!r}")
            out[str(name)] = int(value)
        else:
            out[str(name)] = float(value)
    return out


def build(spec: str, *, task: str, configuration: str, params: Any, control_period: float,
          gains: Mapping[str, float] | None = None, force_limit: float = math.inf) -> Any:
    """The controller ``spec`` builds for a run, checked against the ``Controller`` protocol;
    ``PluginError`` (one line) if its factory raises or returns something else."""
    plugin = load(spec)
    gains = check_gains(spec, gains, task=task, configuration=configuration)
    given = {"task": task, "configuration": configuration, "params": params, "control_period": control_period,
             "gains": gains, "force_limit": float(force_limit)}
    try:
        controller = plugin.target(**{k: given[k] for k in plugin.keywords})
    except Exception as exc:
        raise PluginError(f"controller spec {spec!r}: its factory raised {type(exc).__name__}: "
                          f"{_first_line(exc)}") from None
    missing = [a for a in _CONTRACT if not hasattr(controller, a)]
    if missing or not callable(controller):
        raise PluginError(f"controller spec {spec!r} returned a {type(controller).__name__}, not a controller "
                          f"(missing {', '.join(missing or ['__call__'])}; ipmj.controllers.base.Controller)")
    names = controller.signal_names
    if isinstance(names, str) or not isinstance(names, Sequence) or not all(isinstance(n, str) for n in names):
        raise PluginError(f"controller spec {spec!r}: signal_names must be a sequence of strings, got {names!r}")
    return controller


def spec_stem(controller: str) -> str:
    """``controller`` as a file-name part: a family as it is, a spec with every character
    outside ``[A-Za-z0-9_.-]`` as ``-`` (``examples.pole_placement-PolePlacement``)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "-", controller)


def versions(spec: str) -> dict[str, str | None]:
    """A fresh copy of ``_versions(spec)``."""
    return dict(_versions(spec))


@functools.lru_cache(maxsize=64)
def _versions(spec: str) -> dict[str, str | None]:
    """The versions a plug-in's run depends on, for its log: ipmj's and the distribution that
    provides the spec's top-level module (None where it is not an installed distribution)."""
    plugin = load(spec)
    top = plugin.module.split(".")[0]
    dist_version = None
    try:
        dists = importlib.metadata.packages_distributions().get(top, [])
        if dists:
            dist_version = importlib.metadata.version(dists[0])
    except Exception:
        dist_version = None
    try:
        ipmj_version = importlib.metadata.version("ipmj")
    except importlib.metadata.PackageNotFoundError:
        ipmj_version = None
    return {"spec": spec, "module": plugin.module, "module_version": dist_version, "ipmj": ipmj_version}
