"""REPORT.md's "Tuning" section: how the `tuned` gain sets were found, and whether each search
converged, with the convergence curves (``ipmj.experiments.convergence``).

It reads the gains file the reproduction used (``ipmj.gains.sets.tuned_gains``: the shipped
``ipmj/tuned_gains.json`` or ``IPMJ_TUNED_GAINS``), draws every search's best-so-far cost
against evaluations to ``figures/tuning_convergence.png`` (``convergence.tuned_figure``: the
shipped gains' figure is copied) and lists, per search, how it ended
(``ipmj.gains.sets.search_ending``: converged by ``ipmj.tuning``'s rule, an isolated spike, or
not converged), its evaluations, restarts and best cost. A file without
search records (written by hand) gets a one-line section saying so.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ipmj.gains import sets as gainsets
from ipmj.tuning.check_table import how_decided
from ipmj.experiments.convergence import searches, tuned_figure

__all__ = ["tuning_section", "FIGURE"]

#: The convergence curves, relative to the reproduction's folder.
FIGURE = "figures/tuning_convergence.png"


def tuning_section(doc: dict[str, Any], out: Path) -> list[str]:
    """The section's markdown lines (with its ``##`` heading); draws ``out/FIGURE``.

    ``doc``: the reproduction's results document (its ``tuning_figure``: the figure already
    drawn beside the runs, not drawn again); ``out``: the folder REPORT.md is written to."""
    source = gainsets.tuned_gains_path() or f"the shipped ipmj/{gainsets.TUNED_GAINS_FILE}"
    try:
        data = gainsets.tuned_gains()
    except (OSError, ValueError) as exc:
        return ["## Tuning", "", f"The tuned gains file ({source}) could not be read: {exc}."]
    found = searches(data)
    lines = ["## Tuning", ""]
    if not found:
        return lines + [f"The tuned gains ({source}) record no search: they were not written by `ipmj tune`."]
    endings = [gainsets.search_ending(r) for _, r in found]
    conv, spikes = endings.count("converged"), endings.count("spike")
    cost = data.get("cost", {})
    lines += [
        f"The `tuned` gain sets ({source}) come from `{data.get('command', 'ipmj tune')}`: "
        f"{cost.get('optimizer', 'CMA-ES')}, {data.get('workers', '?')} workers, "
        f"{_seconds(data.get('wall_s'))} s wall time. {conv} of {len(found)} searches converged "
        f"({cost.get('convergence', 'ipmj.tuning')})"
        + (f"; {spikes} ended at an isolated spike (no neighbour at 0.002 box units within 1% of its best, "
           "along 6 random lines: `ipmj.tuning.neighbourhood`), shipped as the best found" if spikes else "") + ".",
        *_merges(data),
        "",
        "The last column says what, under issue 32's rule, tells the search's end from a plateau: a box "
        "restart of its own, or a check (`python -m ipmj.tuning.check`: one box restart run to CMA-ES's "
        "stagnation horizon, or one that re-found the best); a search nothing decides yet converged by "
        "the rule it ran under (`ipmj/tunes/README.md`).",
        "",
        "| search | ended | evaluations | restarts | best cost | wall time (s) | decided by |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, r in found:
        best = r.get("cost")
        lines.append(f"| {name} | {_ending(r)} | {r.get('evaluations', '?')} | "
                     f"{len(r.get('restarts', []))} | "
                     f"{f'{best:.4g}' if isinstance(best, (int, float)) else '—'} | "
                     f"{_seconds(r.get('wall_s'), '—')} | {how_decided(r) if 'restarts' in r else '—'} |")
    if not (doc.get("tuning_figure") == FIGURE and (Path(out) / FIGURE).is_file()):  # else drawn beside the runs
        tuned_figure(Path(out) / FIGURE)
    lines += ["", f"![best cost so far against evaluations, one line per restart]({FIGURE})"]
    return lines


def _ending(record: dict[str, Any]) -> str:
    """The table's cell of how a search ended: converged, a spike with its neighbours' cost
    ratios, or **not converged**."""
    ended = gainsets.search_ending(record)
    if ended == "spike":
        ratios = (record.get("spike") or {}).get("ratios") or []
        return (f"spike (neighbours x{min(ratios):.2f}-x{max(ratios):.2f} its cost)" if ratios else "spike")
    return "converged" if ended == "converged" else "**not converged**"


def _seconds(value: Any, missing: str = "?") -> str:
    """A recorded wall time to the second (a tenth below 100 s); ``missing`` where there is none."""
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return missing
    return f"{value:.1f}" if value < 100 else f"{value:.0f}"


def _merges(data: dict[str, Any]) -> list[str]:
    """A paragraph on the file's later merges (``ipmj tune --merge``: the searches they replaced,
    each merge's command and time, and its reason where the file gives one); none if it has none."""
    merges = data.get("merges") or []
    if not merges:
        return []
    items, last_why = [], None
    for m in merges:
        what = ", ".join(m.get("combinations", [])) or "nothing"
        took = f", {_seconds(m['wall_s'])} s" if "wall_s" in m else ""
        # A reason is written out once, where it first appears (a batch of merges shares one).
        why = "" if not m.get("why") else "; why: as above" if m["why"] == last_why else f"; why: {m['why']}"
        last_why = m.get("why")
        outcome = f"; {m['outcome']}" if m.get("outcome") else ""
        items.append(f"- {what}: `{m.get('command', '?')}`{took}{why}{outcome}")
    return ["", f"{len(merges)} later runs replaced searches of that file, the last one of each search counting "
                "(the file's `merges`, in order):", "", *items]
