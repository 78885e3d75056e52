"""Gain sets as data: typed, frozen records per controller family, and which set a run gets.

In code a gain set is a :class:`GainSet`: the family and, per channel role, one record
(:class:`PIDGains`, :class:`AdaptiveGains`, :class:`FuzzyGains`, :class:`HybridGains`), or
for LQR one :class:`LQRGains`. On disk (``ipmj/tuned_gains.json``, what ``ipmj tune`` writes)
and in run logs (metadata ``gains``, read back by ``replay``) it is JSON-friendly data, which
``GainSet.from_dict`` validates and ``GainSet.as_dict`` writes back exactly::

    {"family": "pid",    "channels": {"angle": {"kp", "ki", "kd"}, "position": {...}}}
    {"family": "lqr",    "K": [4 numbers]}            or  {"family": "lqr", "Q_diag": [...], "R": r}
    {"family": "mrac",   "channels": {role: {"kp", "ki", "kd", "gamma_p", "gamma_i", "gamma_d", "gamma_feedback",
                                              ["reference_damping", "reference_frequency"]}}}
    {"family": "fuzzy",  "channels": {role: {"kp", "ki", "kd", "pi_scale", "de_scale", "output_scale"}}}
    {"family": "hybrid", "channels": {role: {"fuzzy": {...fuzzy...}, "adaptive": {...mrac...}}}}

Channel roles are ``angle`` (pendulum angle, reference 0), ``position`` and ``velocity`` (the
task's reference). Which channels a task uses (``channels_for``): with the pendulum hanging,
VI.A's loops act on the cart alone (the paper's Fig. 3); every upright task, and VI.B in both
configurations, adds the angle loop (Fig. 4), since no loop on the cart alone can hold the
pendulum up (``ipmj assess``, erratum 6).

Gain sets (``GAIN_SETS``): ``paper`` is every number the paper gives, verbatim (Tables II and
III, the reported K), completed by the defaults below; ``design`` exists only for LQR: the
paper's design procedure, equations (8)-(11) with its Q and R (``ipmj.paper.printed.LQR_Q_DIAG``,
``LQR_R``), carried out on the linearisation of the run's configuration (``ipmj.gains.build.lqr_law``
solves the Riccati equation and computes N from equation (11)); the paper gives only numbers
for the other families, so they have no ``design`` set; ``tuned`` is read from the data file
(or the job's own, ``ipmj.settings.JobSettings.tuned_gains``: ``ipmj run --tuned-gains``),
parsed once per process into frozen records (a reproduction resolves gains for each of its
hundreds of runs). ``ipmj.gains.build.build_controller`` turns a gain set into a controller.

The values the paper leaves open, in one place (the details of each part are in the
dataclass of defaults of that part's module):

- fuzzy PI+D (``ipmj.controllers.fuzzy.FuzzyDefaults``): seven terms on normalised universes
  [-1, 1], breakpoints every 0.25 (trapezoid shoulders, triangles inside), the
  MacVicar-Whelan diagonal rule table, Mamdani min/max, centroid; the scaling factors
  ``FUZZY_SCALING``;
- adaptive PID (``ipmj.controllers.mrac``): the reference model, and the adaptation gains
  ``MRAC_ADAPTATION``;
- derivative filter of every PID: ``ipmj.controllers.pid.DERIVATIVE_FILTER_TIME`` (10 ms,
  Simulink's default N = 100 1/s);
- noise and steps: ``ipmj.plant.disturbances.PAPER_NOISE``, ``ipmj.problem.tasks.TASKS``.
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import os
from collections.abc import Iterator, Mapping
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any, Protocol

from ipmj.paper import printed as paper
from ipmj import settings as job_settings
from ipmj.gains.records import (
    BEYOND_PAPER, CHANNEL_RECORDS, FAMILIES, FUZZY_SCALING, MRAC_ADAPTATION, SHARED_GAINS, SWINGUP_TUNED, AdaptiveGains,
    FuzzyGains, GainSet, HybridGains, LoopGains, LQRGains, PIDGains, check_family,
)
from ipmj.plant.parameters import check_configuration
from ipmj.paper.readings import DEFAULT_READING, check_reading, reading as get_reading
from ipmj.problem.tasks import task as get_task

__all__ = [
    "FAMILIES", "BEYOND_PAPER", "SWINGUP_TUNED", "SHARED_GAINS", "SHIPPED_PLUGINS", "GAIN_SETS", "DESIGN_FAMILIES",
    "TUNED_GAINS_FILE", "TUNED_GAINS_ENV",
    "FUZZY_SCALING", "MRAC_ADAPTATION",
    "PIDGains", "AdaptiveGains", "FuzzyGains", "HybridGains", "LQRGains", "GainSet", "LoopGains", "CHANNEL_RECORDS",
    "check_family", "check_gain_set", "channels_for", "paper_gain_set", "paper_gains", "design_gain_set",
    "tuned_gains", "tuned_gains_text", "tuned_gains_path", "parse_tuned_gains", "tuned_gain_sets", "resolve",
    "resolve_gains",
    "PLUGIN_GAIN_SETS", "PLUGIN_GAINS_ENV", "default_gain_set", "has_plugin_gains", "plugin_gains", "gains_file",
    "ENDINGS", "search_ending", "search_record", "ending_note",
]

#: ipmj's own plug-ins whose tuned gains ship in ipmj's tuned-gains file, theirs by default
#: where it has them: the MPC (``BEYOND_PAPER``) and the swing-up's energy controller
#: (``SWINGUP_TUNED``), and the catches that share its gains (``SHARED_GAINS``).
SHIPPED_PLUGINS = (*BEYOND_PAPER, *SWINGUP_TUNED, *SHARED_GAINS)
#: Gain sets (docs/design.md).
GAIN_SETS = ("paper", "design", "tuned")
#: Gain sets of a plug-in controller (``ipmj.gains.plugins``): ``default``, its own defaults (empty
#: gains), or ``tuned``, its entry in a tuned-gains file (``ipmj tune --controller SPEC`` writes one).
PLUGIN_GAIN_SETS = ("default", "tuned")
#: The environment variable a user may set to name a file of plug-in tuned gains, read before
#: the tuned-gains file (``ipmj reproduce --gains FILE`` sets ``JobSettings.plugin_gains``).
PLUGIN_GAINS_ENV = job_settings.ENVIRONMENT["plugin_gains"]
#: The families that have a ``design`` gain set: only LQR, whose design procedure the paper gives.
DESIGN_FAMILIES = ("lqr",)
#: The tuned gain sets, written by ``ipmj tune`` (``ipmj/tuning.py``), shipped in ``ipmj/``.
TUNED_GAINS_FILE = "tuned_gains.json"
#: The environment variable a user may set to name a tuned-gains file to use instead
#: (``ipmj run --tuned-gains`` sets ``JobSettings.tuned_gains``).
TUNED_GAINS_ENV = job_settings.ENVIRONMENT["tuned_gains"]
#: Independent tunes of the searches the paper's claims rest on, ``tunes/tune_S.json`` in
#: ``ipmj/`` (``ipmj tune --seed S``): tune S >= 1 of a scenario's ``tuned`` gains. Tune 0 is
#: the tuned-gains file itself (``TUNED_GAINS_FILE``, or ``TUNED_GAINS_ENV``'s), what ``tuned``
#: gives by default.
TUNES_FOLDER = "tunes"
#: The environment variable a user may set to name a folder of ``tune_S.json`` files to use
#: instead (your own tunes: ``JobSettings.tunes``).
TUNES_ENV = job_settings.ENVIRONMENT["tunes"]


def tunes_folder():
    """The folder of the independent tunes: the job's (``JobSettings.tunes``), else ipmj's own."""
    own = job_settings.current().tunes
    return Path(own) if own else resources.files("ipmj").joinpath(TUNES_FOLDER)


def tune_file(tune: int) -> str | None:
    """The file of independent tune ``tune`` (None for tune 0: the tuned-gains file)."""
    if tune == 0:
        return None
    return str(tunes_folder().joinpath(f"tune_{tune}.json"))


def available_tunes() -> tuple[int, ...]:
    """The tunes there are: 0 and every ``tune_S.json`` (S >= 1) of ``tunes_folder``, in order."""
    folder = tunes_folder()
    found = []
    if folder.is_dir():
        for f in folder.iterdir():
            stem = f.name.removeprefix("tune_").removesuffix(".json")
            if f.name.startswith("tune_") and f.name.endswith(".json") and stem.isdigit() and int(stem) > 0:
                found.append(int(stem))
    return (0, *sorted(found))


def check_tune(tune: int, gain_set: str) -> int:
    """``tune`` if it is a tune there is and goes with ``gain_set`` (only ``tuned`` has tunes
    other than 0), else a one-line ``ValueError`` saying what is allowed."""
    if isinstance(tune, bool) or not isinstance(tune, int):
        raise ValueError(f"tune must be an integer, got {tune!r}")
    if tune == 0:
        return tune
    if gain_set != "tuned":
        raise ValueError(f"tune {tune} applies to the tuned gains only, not to gains {gain_set!r}")
    tunes = available_tunes()
    if tune not in tunes:
        raise ValueError(f"there is no tune {tune}; the tunes are {', '.join(map(str, tunes))} "
                         f"(0: {TUNED_GAINS_FILE}, the others: {tunes_folder()}/tune_S.json)")
    return tune


def tune_data(tune: int) -> Mapping[str, Any]:
    """The contents of tune ``tune``'s file (tune 0: the tuned-gains file), read once per process."""
    return _tune_json(tuned_gains_path() if tune == 0 else tune_file(tune))


@functools.lru_cache(maxsize=8)
def _tune_json(path: str | None) -> Mapping[str, Any]:
    return json.loads(_tuned_text(path))


#: How a search ended (its record's ``ended``, ``ipmj.tuning``): converged by the rule, at an
#: isolated spike (``ipmj.tuning.neighbourhood``: no neighbour at 0.002 box units within 1% of
#: its best, so no restart can agree with it), or neither (stopped at a cap).
ENDINGS = ("converged", "spike", "not converged")


def search_ending(record: Mapping[str, Any]) -> str:
    """One of ``ENDINGS`` for a search record of ``ipmj tune``: its ``ended`` where it has one
    (records written before it existed: ``converged`` true or false), but ``not converged``
    where a box restart of ``ipmj.tuning.check`` beat its best (its ``check``)."""
    check = record.get("check")
    if isinstance(check, Mapping) and check.get("verdict") == "beaten":
        return "not converged"
    ended = record.get("ended")
    if ended in ENDINGS:
        return ended
    return "converged" if record.get("converged") else "not converged"


def search_record(tune: int, family: str, configuration: str, task_name: str) -> Mapping[str, Any] | None:
    """Tune ``tune``'s search record of one loop, or None where its file has none."""
    record = tune_data(tune).get("search", {}).get(family, {}).get(configuration, {}).get(task_name)
    return record if isinstance(record, Mapping) else None


def tune_search_gap(tune: int, family: str, configuration: str, task_name: str) -> str | None:
    """Why tune ``tune``'s gains for one loop do not count as a finished tune of it, or None
    where they do: ``"has no gains for it"``, ``"did not converge"`` where the file's search
    record (``ipmj tune`` writes one per search) says it neither converged nor ended at a spike
    (``search_ending``), or that a box restart of ``ipmj.tuning.check`` beat its best. Gains without a search record (a file of your own) count as given."""
    data = tune_data(tune)
    entry = data.get("gains", {}).get(family, {}).get(configuration, {}).get(task_name)
    if entry is None:
        return "has no gains for it"
    record = search_record(tune, family, configuration, task_name)
    if record is not None and search_ending(record) == "not converged":
        check = record.get("check") or {}
        if check.get("verdict") == "beaten":
            return f"was beaten by a box restart ({check['best']:.4g} against {check['recorded_best']:.4g})"
        return "did not converge"
    return None


def ending_note(tune: int, family: str, configuration: str, task_name: str) -> str | None:
    """A one-line note on gains that are not a converged search's (``ipmj run`` prints it), or
    None: tune ``tune``'s search of the loop ended at a spike, or did not converge."""
    record = search_record(tune, family, configuration, task_name)
    if record is None:
        return None
    ended = search_ending(record)
    which = f"tune {tune}'s " if tune else "the tuned gains' "
    name = f"{family}/{configuration}/{task_name}"
    if ended == "spike":
        spike = record.get("spike") or {}
        ratios = spike.get("ratios") or []
        span = f" (its neighbours cost x{min(ratios):.3f} to x{max(ratios):.3f} its best)" if ratios else ""
        return (f"{which}{name} search ended at an isolated spike{span}: these gains are the best found, "
                "not a converged optimum")
    if ended == "not converged":
        return f"{which}{name} search did not converge: these gains are its best, not a converged tune"
    return None


def check_gain_set(gain_set: str, family: str | None = None) -> str:
    """``gain_set`` if it is one of ``GAIN_SETS`` (and, given ``family``, one that family has;
    for a plug-in spec one of ``PLUGIN_GAIN_SETS``), else a one-line ``ValueError`` saying what
    is allowed."""
    if family is not None and family not in FAMILIES:
        if gain_set not in PLUGIN_GAIN_SETS:
            raise ValueError(f"gains of the plug-in controller {family!r} must be one of "
                             f"{', '.join(PLUGIN_GAIN_SETS)}; got {gain_set!r}")
        return gain_set
    if gain_set not in GAIN_SETS:
        raise ValueError(f"gains must be one of {', '.join(GAIN_SETS)}; got {gain_set!r}")
    if gain_set == "design" and family is not None and family not in DESIGN_FAMILIES:
        others = ", ".join(f for f in FAMILIES if f not in DESIGN_FAMILIES)
        raise ValueError(f"gain set 'design' exists only for {', '.join(DESIGN_FAMILIES)}: the paper gives only "
                         f"numbers for {others}, no design procedure (use paper or tuned); got controller {family!r}")
    return gain_set


def default_gain_set(controller: str, *, task: str | None = None, configuration: str | None = None) -> str:
    """The gain set a run of ``controller`` gets unless told: ``tuned`` for the five families,
    ``default`` (its own defaults) for a plug-in; for ipmj's own plug-ins whose tuned gains ship
    (``SHIPPED_PLUGINS``: the MPC, the swing-up's ``energy``...) ``tuned`` where the tuned-gains
    file has them for ``task`` and ``configuration`` (both given), else ``default`` (``ipmj
    run`` says so)."""
    if controller in FAMILIES:
        return "tuned"
    if controller in SHIPPED_PLUGINS and (task is None or configuration is None
                                          or has_plugin_gains(controller, configuration, task)):
        return "tuned"
    return "default"


def has_plugin_gains(spec: str, configuration: str, task_name: str) -> bool:
    """Whether ``plugin_gains`` finds tuned gains of ``spec`` for the configuration and task."""
    try:
        plugin_gains(spec, configuration, task_name)
    except ValueError:
        return False
    return True


def channels_for(task_name: str, configuration: str) -> tuple[str, ...]:
    """Channel roles of a loop controller for ``task_name`` on ``configuration`` (module docstring)."""
    t = get_task(task_name)
    check_configuration(configuration)
    tracked = t.output  # position or velocity
    if task_name == "balance" or configuration == "upright":
        return ("angle", tracked)
    return (tracked,)


# --------------------------------------------------------------------------- resolution


def _paper_pid(task_name: str, velocity_loop: bool = False) -> dict[str, PIDGains]:
    """Tables II and III verbatim: VI.A has one loop on the cart, VI.B an angle and a position
    loop; with ``velocity_loop`` (the ``table2-velocity-loop`` reading, position task) Table
    II's Velocity row joins the Position row, on the cart speed."""
    if task_name == "balance":
        return {role: PIDGains(**g) for role, g in paper.PID_TABLE_III.items()}
    if velocity_loop:
        return {role: PIDGains(**paper.PID_TABLE_II[role]) for role in ("position", "velocity")}
    return {task_name: PIDGains(**paper.PID_TABLE_II[task_name])}


def paper_gain_set(family: str, task_name: str, configuration: str, *,
                   reading: str = DEFAULT_READING) -> GainSet:
    """The ``paper`` gain set: every number the paper gives, verbatim; the rest defaults.

    The paper prints loops for VI.A on the cart alone even where the pendulum is upright:
    they are kept as printed (and fall), never completed silently. ``reading``: a reading of
    ``ipmj.paper.readings.READINGS`` that applies to ``family`` and ``task_name`` (``ValueError``
    otherwise); the ``table2-velocity-loop`` one adds the velocity channel. One frozen record
    per arguments, however they are passed.
    """
    return _paper_gain_set(family, task_name, configuration, reading)


@functools.lru_cache(maxsize=None)
def _paper_gain_set(family: str, task_name: str, configuration: str, reading: str) -> GainSet:
    check_family(family)
    get_task(task_name)
    check_configuration(configuration)
    check_reading(reading, controller=family, task=task_name, gains="paper")
    if family == "lqr":
        return GainSet("lqr", lqr=LQRGains(K=paper.K_REPORTED))
    pid = _paper_pid(task_name, get_reading(reading).velocity_loop)
    if family == "pid":
        return GainSet("pid", pid)
    if family == "mrac":
        return GainSet("mrac", {r: AdaptiveGains.from_pid(g) for r, g in pid.items()})
    if family == "fuzzy":
        return GainSet("fuzzy", {r: FuzzyGains.from_pid(g) for r, g in pid.items()})
    return GainSet("hybrid", {r: HybridGains(FuzzyGains.from_pid(g), AdaptiveGains.from_pid(g))
                              for r, g in pid.items()})


@functools.lru_cache(maxsize=None)
def design_gain_set(family: str, task_name: str, configuration: str) -> GainSet:
    """The ``design`` gain set: LQR designed by the paper's procedure, equations (8)-(11) with
    its ``Q = diag(LQR_Q_DIAG)`` and ``R = LQR_R``, on the linearisation of ``configuration``
    (the weights are the record; ``ipmj.gains.build.lqr_law`` turns them into K and N). ``ValueError``
    for any other family (``check_gain_set``)."""
    check_family(family)
    check_gain_set("design", family)
    get_task(task_name)
    check_configuration(configuration)
    return GainSet("lqr", lqr=LQRGains(Q_diag=paper.LQR_Q_DIAG, R=paper.LQR_R))


def paper_gains(family: str, task_name: str, configuration: str, *,
                reading: str = DEFAULT_READING) -> dict[str, Any]:
    """``paper_gain_set`` in its JSON form (a fresh copy per call)."""
    return paper_gain_set(family, task_name, configuration, reading=reading).as_dict()


def tuned_gains_path() -> str | None:
    """The job's tuned-gains file (``JobSettings.tuned_gains``), or None: the file shipped with ipmj."""
    return job_settings.current().tuned_gains


@functools.lru_cache(maxsize=8)
def _tuned_text(path: str | None) -> str:
    # Read once per process and file: a reproduction resolves gains for every one of its runs.
    if path is None:
        return resources.files("ipmj").joinpath(TUNED_GAINS_FILE).read_text()
    return Path(path).read_text()


def tuned_gains_text() -> str:
    """The text of the tuned-gains data file (``tuned_gains_path``), read once per process."""
    return _tuned_text(tuned_gains_path())


def tuned_gains() -> dict[str, Any]:
    """The contents of the tuned-gains data file (``tuned_gains_path``; a fresh copy per call)."""
    return json.loads(tuned_gains_text())


def parse_tuned_gains(data: Any, source: str = TUNED_GAINS_FILE) -> Mapping[tuple[str, str, str], GainSet]:
    """The gain sets of tuned-gains data (``{"gains": {family: {configuration: {task: gain set}}}}``),
    ``(family, configuration, task) -> GainSet``; ``ValueError`` naming the entry that is wrong."""
    if not isinstance(data, Mapping) or not isinstance(data.get("gains", {}), Mapping):
        raise ValueError(f"{source}: not tuned-gains data (an object with a \"gains\" object)")
    out = {}
    for family, by_conf in data.get("gains", {}).items():
        if not (isinstance(by_conf, Mapping) and all(isinstance(v, Mapping) for v in by_conf.values())):
            raise ValueError(f"{source}, gains.{family}: expected configuration -> task -> gain set")
        for configuration, by_task in by_conf.items():
            for task_name, entry in by_task.items():
                if family not in FAMILIES and _is_spec(family):  # a plug-in's: its parameters by name
                    _plugin_entry(entry, f"{source}, gains.{family}.{configuration}.{task_name}")
                    continue
                try:
                    out[(family, configuration, task_name)] = GainSet.from_dict(entry, family=family)
                except (ValueError, TypeError, AttributeError) as exc:
                    raise ValueError(f"{source}, gains.{family}.{configuration}.{task_name}: {exc}") from None
    return MappingProxyType(out)


def _is_spec(name: str) -> bool:
    """Whether ``name``, not a family, is a plug-in spec (``module:NAME`` or a registered name)."""
    from ipmj.gains.plugins import registered

    return ":" in name or name in registered()


def _plugin_entry(entry: Any, where: str) -> dict[str, float]:
    """A plug-in's entry of tuned-gains data, ``{name: finite number}``, or ``ValueError``."""
    if not isinstance(entry, Mapping) or not all(
            isinstance(k, str) and not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)
            for k, v in entry.items()):
        raise ValueError(f"{where}: a plug-in's gains must map parameter names to finite numbers, got {entry!r}")
    return {k: float(v) for k, v in entry.items()}


def plugin_gains(spec: str, configuration: str, task_name: str) -> dict[str, float]:
    """The tuned gains of the plug-in ``spec`` for a configuration and task: its entry in the
    job's plug-in gains file (``JobSettings.plugin_gains``), else in the tuned-gains file (``tuned_gains_path``), else
    for a plug-in of ``SHARED_GAINS`` the entry of the one whose gains it shares; ``ValueError``
    saying how to make one where none has it."""
    # The plug-in file where one is given, then the tuned-gains file in use (None: ipmj's own).
    sources = [p for p in (job_settings.current().plugin_gains,) if p] + [tuned_gains_path()]
    for name in (spec, *((SHARED_GAINS[spec],) if spec in SHARED_GAINS else ())):
        for path in dict.fromkeys(sources):
            data = _tune_json(path)  # parsed once per process and file: looked up per run
            entry = data.get("gains", {}).get(name, {}).get(configuration, {}).get(task_name) \
                if isinstance(data, Mapping) and isinstance(data.get("gains", {}), Mapping) else None
            if entry is not None:
                return _plugin_entry(entry, f"{path or TUNED_GAINS_FILE}, gains.{name}.{configuration}.{task_name}")
    where = " or ".join(p for p in dict.fromkeys(sources) if p) or TUNED_GAINS_FILE
    raise ValueError(f"no tuned gains for {spec} / {configuration} / {task_name} in {where}; run "
                     f"`ipmj tune --controller {spec} --out FILE` and pass the file (--tuned-gains FILE, "
                     "or --gains FILE to ipmj reproduce), or use --gains default")


@functools.lru_cache(maxsize=8)
def _parsed(path: str | None) -> Mapping[tuple[str, str, str], GainSet]:
    return parse_tuned_gains(json.loads(_tuned_text(path)), path or TUNED_GAINS_FILE)


def tuned_gain_sets() -> Mapping[tuple[str, str, str], GainSet]:
    """The data file's gain sets, ``(family, configuration, task) -> GainSet``, parsed once."""
    return _parsed(tuned_gains_path())


def resolve(family: str, gain_set: str, task_name: str, configuration: str, *,
            reading: str = DEFAULT_READING, tune: int = 0) -> GainSet:
    """Gain set ``gain_set`` (``paper``, ``design`` or ``tuned``) of ``family`` for a task and
    configuration, under ``reading`` (``ipmj.paper.readings``), from independent tune ``tune`` (tuned
    gains only: ``TUNES_FOLDER``); ``ValueError`` for ``design`` of a family other than LQR,
    where the reading does not apply, or a tune that has no such search."""
    check_family(family)
    check_gain_set(gain_set, family)
    check_reading(reading, controller=family, task=task_name, gains=gain_set)
    check_tune(tune, gain_set)
    if tune:
        try:
            return _parsed(tune_file(tune))[(family, configuration, task_name)]
        except KeyError:
            raise ValueError(f"tune {tune} has no gains for {family} / {configuration} / {task_name}: the "
                             f"independent tunes cover the searches the paper's claims rest on") from None
    if gain_set == "paper":
        return paper_gain_set(family, task_name, configuration, reading=reading)
    if gain_set == "design":
        return design_gain_set(family, task_name, configuration)
    try:
        return tuned_gain_sets()[(family, configuration, task_name)]
    except KeyError:
        raise ValueError(
            f"no tuned gains for {family} / {configuration} / {task_name} "
            f"in {tuned_gains_path() or TUNED_GAINS_FILE}; run `ipmj tune`"
        ) from None


class _ScenarioLike(Protocol):
    controller: str
    task: str
    configuration: str
    gains: str
    reading: str


def resolve_gains(scenario: _ScenarioLike) -> dict[str, Any]:
    """The gain set of ``scenario`` (an ``ipmj.runs.scenario.Scenario``) in its JSON form, as run
    metadata records it (a fresh copy per call); for a plug-in, its parameters by name (empty:
    its defaults)."""
    if scenario.controller not in FAMILIES:
        check_gain_set(scenario.gains, scenario.controller)
        if scenario.gains == "default":
            return {}
        return plugin_gains(scenario.controller, scenario.configuration, scenario.task)
    return resolve(scenario.controller, scenario.gains, scenario.task, scenario.configuration,
                   reading=getattr(scenario, "reading", DEFAULT_READING), tune=getattr(scenario, "tune", 0)).as_dict()


@contextlib.contextmanager
def gains_file(path: str | os.PathLike | None, *, plugin: bool = False) -> Iterator[None]:
    """Within the block (and in its workers: the job's settings travel to them) the ``tuned``
    gain sets come from ``path``: ``JobSettings.tuned_gains``, or with ``plugin`` a plug-in's,
    ``JobSettings.plugin_gains``; None: no change."""
    if path is None:
        yield
        return
    with job_settings.using(**{"plugin_gains" if plugin else "tuned_gains": str(path)}):
        yield
