"""How each search of some gains files stands under the convergence rule: a Markdown table.

For every search of each file (``ipmj tune``'s records): how it ended
(``ipmj.gains.sets.search_ending``), its cost, and what under issue 32's rule decides it: its own
box restart (``search.confirmed``), a check (``ipmj.tuning.check``) that ran as a full test or
re-found the best (``check_holds``), a check that beat it and the continued search
(``ipmj.tuning.continuation``), or nothing yet (a check capped or stalled before the stagnation
horizon, or none). ``ipmj/tunes/README.md`` prints it for the claims' searches.

    python -m ipmj.tuning.check_table FILE ... [--searches F/C/T ...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from ipmj.gains.sets import search_ending
from ipmj.tuning.check import check_holds, record_dimension
from ipmj.tuning.search import confirmed

__all__ = ["how_decided", "table", "main"]


def how_decided(record: dict[str, Any]) -> str:
    """What decides ``record`` under the rule, in a few words (module docstring)."""
    n = record_dimension(record)
    check = record.get("check")
    if "continued" in record:
        steps, c = [], record["continued"]
        while c:
            if c.get("check_best") is None:
                steps.append(f"its own box restart confirmed {c['from_cost']:.4g} before its budget ran out: "
                             "continued from there")
            elif c["check_best"] < c["from_cost"] * 0.99:
                steps.append(f"a check beat it ({c['check_best']:.4g} against {c['from_cost']:.4g}): continued "
                             "from the check's point")
            else:
                steps.append(f"a check confirmed {c['from_cost']:.4g} ({c['check_best']:.4g}) before it converged: "
                             "continued from there")
            c = c.get("previous")
        text = "; then ".join(reversed(steps))
        if check and record.get("converged_by") == "check":
            text += f"; a later check confirmed it ({check['best']:.4g}, {check['generations']} generations)"
        elif check and check.get("verdict") == "beaten":
            text += f"; a later check beat it ({check['best']:.4g})"
        return text
    if check and check.get("verdict") == "beaten":
        return f"check beat it ({check['best']:.4g} against {check['recorded_best']:.4g})"
    if confirmed(record.get("restarts", []), dimension=n):
        return "its own box restart"
    if check and check_holds(check, n):
        how = "re-found the best" if check["best"] <= check["recorded_best"] * 1.01 else "a full test"
        return f"check confirmed ({check['best']:.4g}, {how}, {check['generations']} generations)"
    if check:
        return (f"**not decided**: its check stopped at {check['generations']} generations "
                f"({check.get('stop', '?')}) at {check['best']:.4g}, before the stagnation horizon")
    return "**not checked**"


def table(paths: list[Path], searches: list[str] | None = None) -> str:
    """The Markdown table of ``paths``' searches (those named in ``searches``, else all)."""
    rows = ["| file | search | ended | cost | decided by |", "|---|---|---|---|---|"]
    for path in paths:
        data = json.loads(Path(path).read_text())
        for f, by_c in data.get("search", {}).items():
            for c, by_t in by_c.items():
                for t, record in by_t.items():
                    name = f"{f}/{c}/{t}"
                    if (searches and name not in searches) or "same_problem_as" in record:
                        continue
                    rows.append(f"| {Path(path).name} | {name} | {search_ending(record)} | {record['cost']:.4g} | "
                                f"{how_decided(record)} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    """Print ``table`` of the files named."""
    ap = argparse.ArgumentParser(prog="python -m ipmj.tuning.check_table", description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+", type=Path)
    ap.add_argument("--searches", nargs="+", metavar="F/C/T", default=None)
    args = ap.parse_args(argv)
    print(table(args.files, args.searches))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
