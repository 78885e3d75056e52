"""The report's section "Beyond the paper: swing-up": from hanging at rest to upright.

A whole reproduction (``ipmj reproduce`` without ``--tables``: the swing-up is no table of the
paper) runs the task ``swingup`` (``ipmj.problem.tasks.SWINGUP``: hanging at rest to upright, the
cart back at 0, on a +-0.4 m track) with each controller of ``ROWS``: the energy controller
with its LQR catch and with the hybrid's catch (``ipmj.swingup``), and the trajectory tracker
(``ipmj.trajectory``). Each runs nominal, under the paper's noise (the ``disturbance``
condition, on the tables' seeds) and under VI.B's variation (``mass_length_variation``), at
the tables' actuator limit. Every run lasts the task's 10 s at 1 kHz, ``--quick`` or not: a
swing-up takes seconds, and a shorter record could not show it stays up. These are few runs.

``jobs`` plans the runs; ``bound_job`` looks up (or computes) the time-optimal swing-up on a
worker, beside the runs; ``figure_spec`` draws the nominal energy run with its switches
marked (``ipmj.experiments.figures.swingup_spec``); ``summarise`` gives results.json's
``swingup``, and ``render`` the section. A row whose runs cannot be made (an error, a plug-in
that does not load here) shows its status and reason instead of numbers.

A swing-up time below the time-optimal lower bound cannot be a swing-up: were the index ever
to give one (its bands widen under noise, ``ipmj.indices.evaluation``), the run is counted as ``below
the floor``, never averaged.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ipmj.experiments.runner import Job, short_reason
from ipmj.experiments.tables import FORCE_LIMIT

__all__ = ["TASK", "CONFIGURATION", "MEASURE", "ROWS", "CONDITIONS", "FIGURE", "FIGURE_SPEC", "MODE", "scenario",
           "jobs", "loadable", "bound_job", "figure_spec", "summarise", "render"]

TASK = "swingup"
CONFIGURATION = "upright"
#: The index's measure (``ipmj.indices.evaluation.MEASURES``).
MEASURE = "swing-up"
#: The section's rows: (controller spec, label).
ROWS = (("energy", "energy, LQR catch"), ("energy-hybrid", "energy, hybrid catch"), ("trajectory", "trajectory"))
#: The conditions each row runs: nominal, the paper's noise, VI.B's parameter variation.
CONDITIONS = ("nominal", "disturbance", "mass_length_variation")
#: The figure: the nominal run of ``FIGURE_SPEC``, relative to the reproduction's folder (in a
#: folder of the section's own beside the tables' figures).
FIGURE = "figures/swingup/energy_nominal.png"
FIGURE_SPEC = "energy"
#: The energy controller's mode signal (0 pump, 1 catch): its changes are the switches.
MODE = "energy_mode"
#: What the nominal runs send back beside the state (``runner.Job``): for the figure.
SIGNALS = ("force_applied", "pendulum_energy_error")


def scenario(spec: str, condition: str, seed: int = 0):
    """The ``Scenario`` of a run of the section: ``spec`` on the swing-up under ``condition``,
    with its default gain set there (tuned where ipmj's tuned-gains file has the swing-up),
    the tables' actuator limit (N) and the task's 10 s horizon."""
    from ipmj.gains.sets import default_gain_set
    from ipmj.runs.scenario import Scenario

    return Scenario(controller=spec, task=TASK, condition=condition, configuration=CONFIGURATION,
                    gains=default_gain_set(spec, task=TASK, configuration=CONFIGURATION), seed=seed,
                    force_limit=FORCE_LIMIT)


def loadable(spec: str) -> str | None:
    """None where the plug-in ``spec`` loads here, else why not (one line): such a row is not
    run (its runs would fail the whole reproduction as a failure of the environment)."""
    from ipmj.gains.plugins import PluginError, load

    try:
        load(spec)
    except PluginError as exc:
        return str(exc)
    return None


def jobs(*, seeds: int, log_dir: str | None, all_logs: bool = False, video_dir: str | None = None,
         specs: Sequence[str] | None = None) -> list[Job]:
    """The section's runs: each of ``specs`` (default every row's that loads) nominal, under
    noise on seeds ``0..seeds-1`` and under VI.B's variation. The logs follow the tables' rule
    (seed 0 of each cell, and the runs that did not complete); the nominal runs send back
    their trajectory for the figure, and ``video_dir`` gets the figure's run as a video."""
    specs = [s for s, _ in ROWS if loadable(s) is None] if specs is None else list(specs)
    out = []
    for spec in specs:
        for condition in CONDITIONS:
            for seed in range(seeds if condition == "disturbance" else 1):
                nominal = condition == "nominal"
                out.append(Job(scenario(spec, condition, seed), (MEASURE,), trajectory=nominal, log_dir=log_dir,
                               video_dir=video_dir if nominal and spec == FIGURE_SPEC else None,
                               log_always=all_logs or seed == 0, signals=SIGNALS if nominal else (),
                               events=(MODE,) if nominal else ()))
    return out


def _spec():
    from ipmj.bounds import BoundSpec

    return BoundSpec(TASK, CONFIGURATION, force_limit=FORCE_LIMIT)


def bound_job(args: tuple[str | None, bool]) -> dict[str, Any]:
    """The time-optimal swing-up (``ipmj.bounds``), on a worker: ``args`` is ``(previous,
    compute)``, an earlier output's bound file (or None) and whether to compute a bound that
    no file has (minutes; ``--quick`` does not). Returns ``{"bound": {"settling_time",
    "lower", "lower_argument", "peak_travel", "peak_force"}, "entry": the cache entry}`` (s, s,
    m, N), or ``{"bound": {"error": why}}``: the section then shows "—" and the reason."""
    import numpy as np

    from ipmj.bounds import cache, simulate_forces

    previous, compute = args
    try:
        spec = _spec()
        key = cache.key_hash(spec)
        entry = None
        for source in ([Path(previous)] if previous else []) + ([] if compute else [cache.SHIPPED]):
            found = cache.read(source).get(key)
            if found is not None and found.get("key") == spec.key():
                entry = found
                break
        if entry is None:
            if not compute:
                raise LookupError("not in ipmj's bound file; `ipmj bound --task swingup` computes it (minutes), "
                                  "as a reproduction without --quick does")
            entry = cache.bound(spec)  # ipmj's shipped bound, else computed
        forces = np.asarray(entry["forces"], dtype=float)
        states = simulate_forces(spec, forces)
        summary = {"settling_time": float(entry["settling_time"]), "lower": entry.get("lower"),
                   "lower_argument": entry.get("lower_argument"),
                   "peak_travel": float(np.max(np.abs(states[:, 2]))), "peak_force": float(np.max(np.abs(forces)))}
    except Exception as exc:  # noqa: BLE001 - the report says why, and goes on
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        return {"bound": {"error": f"{type(exc).__name__}: {first}"}}
    return {"bound": summary, "entry": entry}


def figure_spec(result: Mapping[str, Any], path: str) -> dict[str, Any] | None:
    """The figure of the nominal run ``result`` (``runner.run_job``'s; its trajectory with the
    force, the energy error and the mode's switches), or None where it has no trajectory."""
    from ipmj.experiments.figures import swingup_spec
    from ipmj.problem.tasks import SWINGUP

    if not result.get("trajectory"):
        return None
    ix = (result.get("measures") or {}).get(MEASURE) or {}
    label = dict(ROWS).get(result["scenario"]["controller"], result["scenario"]["controller"])
    return swingup_spec(path, result["trajectory"], swingup_time=ix.get("swingup_time"),
                        title=f"{label} ({result['scenario']['gains']} gains), swing-up, nominal",
                        track=SWINGUP.track_limit, force_limit=FORCE_LIMIT, angle_band=SWINGUP.bands.angle)


# --- results.json's ``swingup`` ---------------------------------------------------------------


def _cell(result: Mapping[str, Any] | None) -> dict[str, Any]:
    """One run: status, reason, its swing-up indices (None where not swung up) and a text."""
    if result is None:
        return {"status": "error", "reason": "not run", "swingup_time": None, "text": "error: not run"}
    ix = (result.get("measures") or {}).get(MEASURE) or {}
    out = {"status": result["status"], "reason": result.get("reason") or "", "end_time": result.get("end_time"),
           **{k: ix.get(k) for k in ("swingup_time", "peak_travel", "peak_force", "energy_error_iae", "angle_band",
                                     "cart_band")}}
    if result["status"] == "completed":
        out["text"] = "not swung up" if out["swingup_time"] is None else f"{out['swingup_time']:.3f}"
    elif result["status"] == "error":
        out["text"] = f"error: {short_reason(out['reason'])}"
    else:
        out["text"] = f"{result['status']} at {result['end_time']:.2f} s ({short_reason(out['reason'])})"
    return out


def _noise(cells: list[dict[str, Any]], lower: float | None, bands: Mapping[str, float]) -> dict[str, Any]:
    """The runs under noise: how many swung up, fell, erred, did not swing up, or gave a time
    below the lower bound ``lower`` (s); the mean, least and largest time of those that swung
    up; the widest angle (rad) and cart (m) bands the noise gave them where wider than the
    task's ``bands`` (the index widens each to five times the record's last RMS: an offset
    counts in it too)."""
    swung = [c["swingup_time"] for c in cells if c["swingup_time"] is not None
             and (lower is None or c["swingup_time"] >= lower)]
    counts = {"k": len(cells), "swung": len(swung),
              "fell": sum(c["status"] in ("fell", "diverged") for c in cells),
              "errors": sum(c["status"] == "error" for c in cells),
              "not_swung": sum(c["status"] == "completed" and c["swingup_time"] is None for c in cells),
              "below_floor": sum(c["swingup_time"] is not None and lower is not None and c["swingup_time"] < lower
                                 for c in cells)}
    mean = sum(swung) / len(swung) if swung else None
    notes = [f"{counts[k]} {word}" for k, word in (("fell", "fell"), ("errors", "erred"), ("not_swung", "not swung up"),
                                                   ("below_floor", "below the floor")) if counts[k]]
    if mean is None:
        errors = sorted({c["text"] for c in cells if c["status"] == "error"})
        text = errors[0] if counts["errors"] == counts["k"] and len(errors) == 1 else "—"
    else:
        text = f"{mean:.3f}"
    widest = {k: max((c[f"{k}_band"] for c in cells if c.get(f"{k}_band") is not None), default=None)
              for k in ("angle", "cart")}
    wider = [f"{k} band up to " + (f"{w:.3f} rad" if k == "angle" else f"{w * 1000:.0f} mm")
             for k, w in widest.items() if w is not None and w > bands[k] * (1 + 1e-9)]
    notes += wider
    text += f" ({counts['swung']} of {counts['k']} swung up" + (f"; {', '.join(notes)}" if notes else "") + ")"
    return {**counts, "mean": mean, "min": min(swung) if swung else None, "max": max(swung) if swung else None,
            "widest_bands": widest, "wider": wider, "text": text}


def summarise(results: Mapping[tuple, Mapping[str, Any]], *, seeds: int, bound: Mapping[str, Any] | None,
              figure: str | None, specs: Sequence[str] | None = None) -> dict[str, Any]:
    """results.json's ``swingup``: per row of ``ROWS`` (``specs``: those run, default all) its
    gain set, nominal run, runs under noise, run under the variation, the nominal run's peaks
    and switches and its ratio to the bound; the bound (``bound_job``'s ``bound``); ``figure``
    (the figure's path in the reproduction, or None)."""
    from ipmj.problem.conditions import condition
    from ipmj.problem.tasks import SWINGUP

    bound = dict(bound or {"error": "not looked up"})
    lower = bound.get("lower") if "error" not in bound else None
    floor = bound.get("settling_time") if "error" not in bound else None
    bands = {"angle": SWINGUP.bands.angle, "cart": SWINGUP.bands.cart}
    rows = []
    for spec, label in ROWS:
        if specs is not None and spec not in specs:
            continue
        why = loadable(spec)  # one that does not load has no scenario: it was not run, and says why

        def cell(condition_name: str, seed: int = 0) -> dict[str, Any]:
            if why is not None:
                return {"status": "error", "reason": why, "swingup_time": None, "text": f"error: {short_reason(why)}"}
            return _cell(results.get(scenario(spec, condition_name, seed).key))

        s0 = None if why is not None else scenario(spec, "nominal")
        nominal = cell("nominal")
        switches = None if s0 is None else (((results.get(s0.key) or {}).get("trajectory") or {}).get("events")
                                            or {}).get(MODE)
        ts = nominal.get("swingup_time")
        rows.append({"spec": spec, "label": label, "gains": "—" if s0 is None else s0.gains, "nominal": nominal,
                     "noise": _noise([cell("disturbance", k) for k in range(seeds)], lower, bands),
                     "variation": cell("mass_length_variation"),
                     "peak_travel": nominal.get("peak_travel"), "peak_force": nominal.get("peak_force"),
                     "ratio": ts / floor if ts is not None and floor else None,
                     "catches": None if switches is None else sum(v == 1.0 for _, v in switches),
                     "releases": None if switches is None else sum(v == 0.0 for _, v in switches),
                     "first_catch": next((t for t, v in (switches or []) if v == 1.0), None)})
    return {"task": TASK, "configuration": CONFIGURATION, "horizon": SWINGUP.duration, "force_limit": FORCE_LIMIT,
            "variation": condition("mass_length_variation").description, "track": SWINGUP.track_limit,
            "bands": bands, "seeds": seeds, "rows": rows, "bound": bound, "figure": figure}


# --- the section ------------------------------------------------------------------------------


def _n(v: float | None, digits: int = 3) -> str:
    return "—" if v is None else f"{v:.{digits}f}"


def _times(n: int) -> str:
    return {0: "never", 1: "once", 2: "twice"}.get(n, f"{n} times")


def _row_line(r: Mapping[str, Any]) -> str:
    nominal = r["nominal"]
    done = nominal["status"] == "completed"
    return (f"| {r['label']} | {r['gains']} | {nominal['text']} | {r['noise']['text']} | {r['variation']['text']} | "
            f"{_n(r['peak_travel']) if done else '—'} | {_n(r['peak_force'], 1) if done else '—'} | "
            f"{_n(r['ratio'], 2)} |")


def _bound_line(b: Mapping[str, Any]) -> str:
    if "error" in b:
        return f"| time-optimal bound | — | — ({b['error']}) | — | — | — | — | — |"
    lower = "" if b.get("lower") is None else f" (lower bound {b['lower']:.3f})"
    return (f"| time-optimal bound | — | {b['settling_time']:.3f}{lower} | — | — | {_n(b.get('peak_travel'))} | "
            f"{_n(b.get('peak_force'), 1)} | 1.00 |")


def _conclusion(d: Mapping[str, Any]) -> list[str]:
    """The section's findings, one list item each, from the numbers alone."""
    b = d["bound"]
    out = []
    for r in d["rows"]:
        n, noise, varied = r["nominal"], r["noise"], r["variation"]
        if n["swingup_time"] is not None:
            ratio = f", {r['ratio']:.2f} times the time-optimal swing-up" if r["ratio"] is not None else ""
            text = (f"- `{r['spec']}` swings up nominal in {n['swingup_time']:.3f} s{ratio}, the cart within "
                    f"{r['peak_travel']:.3f} m of the {d['track']:g} m track")
        elif n["status"] == "completed":
            text = f"- `{r['spec']}` does not swing up nominal: the run completes, but never stays in both bands"
        else:
            text = f"- `{r['spec']}` does not swing up nominal: {n['text']}"
        text += f"; under the paper's noise {noise['swung']} of {noise['k']} seeds swing up"
        text += (f" (mean {noise['mean']:.3f} s)" if noise["mean"] is not None else "")
        if noise["swung"] and noise.get("wider"):
            text += f", in bands the noise rule widened ({', '.join(noise['wider'])})"
        text += (f"; under VI.B's variation {varied['swingup_time']:.3f} s." if varied["swingup_time"] is not None
                 else f"; under VI.B's variation: {varied['text']}.")
        out.append(text)
    if "error" in b:
        out.append(f"- The time-optimal swing-up is not in this report ({b['error']}).")
    else:
        out.append(f"- Physics allows no swing-up faster than {b['settling_time']:.3f} s under "
                   f"{d['force_limit']:g} N on this track (the time-optimal trajectory"
                   + (f"; no swing-up at all can take less than {b['lower']:.3f} s" if b.get("lower") is not None
                      else "") + ").")
    return out


def render(doc: Mapping[str, Any]) -> list[str]:
    """``## Beyond the paper: swing-up``'s markdown lines; none where the reproduction ran no
    swing-up (``doc["swingup"]`` absent or None)."""
    d = doc.get("swingup")
    if not d:
        return []
    bands = d["bands"]
    lines = [
        "## Beyond the paper: swing-up", "",
        f"From hanging at rest to upright, the cart back at 0, on a track of +-{d['track']:g} m "
        f"(`ipmj.problem.tasks.SWINGUP`). Every run lasts {d['horizon']:g} s at 1 kHz under the {d['force_limit']:g} N "
        "limit. The index is the swing-up time: the pendulum within "
        f"{bands['angle']:.3f} rad of upright and the cart within {bands['cart'] * 1000:g} mm of 0, to the end of "
        "the run (`ipmj.indices.evaluation`'s `swing-up` measure; under noise each band widens to the noise, as the "
        "tables' do). Leaving the track is a fall. None of it is part of the paper's claims.", "",
        f"| controller | gains | swing-up time, nominal (s) | mean under noise, {d['seeds']} "
        f"seed{'s' if d['seeds'] != 1 else ''} (s) | "
        "VI.B's variation (s) | peak cart travel (m) | peak force (N) | nominal / bound |",
        "|---|---|---|---|---|---|---|---|",
        *(_row_line(r) for r in d["rows"]), _bound_line(d["bound"]), "",
        f"VI.B's variation: {d['variation']}. Peaks are the nominal run's. Under noise the mean is over the "
        "seeds that swung up; the others are "
        "counted, never averaged. Under noise the index widens each band to five times its signal's "
        "fluctuation over the last 20% of the run, about its own mean (an offset is not noise); the cell "
        "says where that exceeds the task's band. A time below the time-optimal lower bound could be no "
        "swing-up: it would be counted as below the floor.",
    ]
    figure_row = next((r for r in d["rows"] if r["spec"] == FIGURE_SPEC), None)
    if d.get("figure"):
        lines += ["", f"![The nominal {FIGURE_SPEC} run: angle, cart, force and energy error]({d['figure']})", "",
                  f"The nominal `{FIGURE_SPEC}` run: the angle, the cart position, the force and the pendulum's "
                  "energy less the upright one (`ipmj.indices.evaluation.swingup_energy_error`). Green lines: a catch "
                  "(pumping to catching); red dashed: a release (back to pumping); dash-dot: swung up."]
    lines += ["", "How this switching relates to the paper's:", "",
              "- The paper's hybrid (eq. 20) runs a fuzzy PI+D and an adaptive PID on the same error at every "
              "tick, and adds them (`ipmj.controllers.hybrid`). Both laws act at once.",
              "- The energy controller switches. One law acts at a time, chosen by the angle: it pumps energy "
              "until |theta| falls below the catch angle, then the catching controller holds the top.",
              "- The switch has hysteresis. The catch lets go only beyond a larger release angle; then pumping "
              "resumes. Near the edge it does not chatter.",
              "- With the hybrid catch the two meet: the switch hands the top to eq. 20's sum."]
    if figure_row is not None and figure_row.get("catches") is not None:
        first = figure_row.get("first_catch")
        lines.append(f"- In the nominal run it caught the pendulum {_times(figure_row['catches'])}"
                     + (f", first at {first:.3f} s" if first is not None else "")
                     + (f", and let go {_times(figure_row['releases'])}." if figure_row["releases"] else
                        ", and never let go."))
    lines += ["", "Conclusion:", "", *_conclusion(d)]
    return lines

