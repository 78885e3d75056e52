"""Check a shipped search under the convergence rule of issue 32: one box restart.

Searches written before the box restart (``ipmj.tuning.search``) converged by agreement alone,
which a plateau passes too. Their record is enough where it holds a box restart run once the
search was within 1% of its best (``search.confirmed``); otherwise ``check_search`` runs one: a
CMA-ES restart from a uniform point of the box with the first restart's step size and cap (at least
twice the stagnation horizon), its stall tested from CMA-ES's stagnation horizon on
(``search.box_generations``), under the search's own cost (``ipmj.tuning.cost``), from a Generator seeded with the tune's
seed, the search's combination and ``CHECK_STREAM``. If it stalls no more than 1% below the
recorded best, the search is ``confirmed``; else ``beaten``, and the search must be rerun (its
record then ends ``not converged``: ``ipmj.gains.sets.search_ending``).

``python -m ipmj.tuning.check FILE [--searches F/C/T ...] [--jobs N]`` checks the searches of
a gains file (all that need it, or those named) and writes each verdict into its record's
``check``: the restart's record, the verdict and the command. A check that stopped before that
horizon (those run before it existed) tested nothing unless it re-found the best: such a
search needs another, and the earlier one moves to ``earlier_checks``; each check runs from a
stream of its own (``check_index``). With ``--continue``, a search its check beats goes on
from the check's point under the rule (``ipmj.tuning.continuation``) and its record is replaced
by the continued search's. A search that ran out of restarts with only the box restart after
its best missing is completed by a check that confirms it (``completes``); one whose own box
restart confirmed its best and only its budget ran out continues with ``--continue`` without a
check (``ipmj.tuning.continuation.own_box_confirms``).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ipmj.tuning import cost as tc
from ipmj.tuning.continuation import own_box_confirms
from ipmj.tuning.driver import Evaluations, search_generator, population_cost, write
from ipmj.tuning.problems import UNIT, problem
from ipmj.tuning.search import (AGREEMENT, SIGMA0, box_generations, confirmed, full_test, locally_converged, popsize,
                                restart, undecimate)

__all__ = ["CHECK_STREAM", "VERDICTS", "needs_check", "check_holds", "record_dimension", "check_cap", "check_index",
           "completes", "check_search", "main"]

#: The last entry of a check's Generator seed: its stream, apart from the search's own.
CHECK_STREAM = 32
#: A check's verdicts.
VERDICTS = ("confirmed", "beaten")


def record_dimension(record: dict[str, Any]) -> int:
    """The number of parameters of a search record's search."""
    return int(record.get("dimension", len(record.get("parameters", [])) or 2))


def check_holds(check: dict[str, Any] | None, dimension: int) -> bool:
    """Whether a ``check`` entry decides its search: it beat the best, re-found it (within 1%),
    or ran as a full test (``search.full_test``) for a search of ``dimension`` parameters."""
    if not check:
        return False
    return (check.get("verdict") == "beaten" or check["best"] <= check["recorded_best"] * (1 + AGREEMENT)
            or full_test(check, dimension))


def needs_check(record: dict[str, Any]) -> bool:
    """Whether a converged search's record is not enough under the rule: it holds no box
    restart that confirms its best (``search.confirmed``), and no check that decides it."""
    n = record_dimension(record)
    return (bool(record.get("converged")) and not confirmed(record.get("restarts", []), dimension=n)
            and not check_holds(record.get("check"), n))


def check_cap(record: dict[str, Any], dimension: int) -> int:
    """The evaluations a check of ``record`` (a search of ``dimension`` parameters) may use: its
    first restart's cap, but at least twice the stagnation horizon's (``box_generations``): a
    check capped before its stall may be tested would decide nothing (``full_test``)."""
    lam = popsize(dimension)
    return max(lam, int(record["budget_evaluations"]) // 2, 2 * lam * box_generations(dimension))


def completes(record: dict[str, Any]) -> bool:
    """Mark ``record`` converged where only a box restart after its best was missing: it ended
    ``not converged`` (its restarts ran out), its restarts agree and its history stalled
    (``search.locally_converged``), and its ``check``, a box restart run after it, ran as a test
    that did not beat the best (``check_holds``, verdict ``confirmed``): the rule, completed by
    the check (``converged_by: "check"``). Returns whether it did."""
    check = record.get("check") or {}
    if record.get("ended") != "not converged" or check.get("verdict") != "confirmed":
        return False
    history = undecimate(record.get("history", []), int(record["evaluations"]))
    if not (check_holds(check, record_dimension(record)) and locally_converged(record.get("restarts", []), history)):
        return False
    record.update(ended="converged", converged=True, converged_by="check")
    return True


def check_search(family: str, configuration: str, task: str, record: dict[str, Any], *,
                 seed: int, jobs: int = 1, cap: int | None = None, index: int = 0,
                 progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """One box restart of that search (module docstring), of at most ``cap`` evaluations
    (default ``check_cap``), from the stream of check ``index`` (``check_index``). Returns the
    ``check`` entry: the restart's record (without its history), its verdict and its wall
    time, s."""
    runs = tc.tuning_runs(family, configuration, task, horizon=record.get("horizon_s"))
    prob = problem(family, configuration, task, horizon=runs[0][0].horizon)
    n = prob.dimension
    if n < 2:
        raise ValueError(f"the {family}/{configuration}/{task} search has one parameter: CMA-ES needs two")
    cap = check_cap(record, n) if cap is None else int(cap)
    rng = _check_seed(seed, family, configuration, task, index)
    start = rng.uniform(0.0, UNIT, n)
    t0 = time.perf_counter()
    with Evaluations(jobs=jobs) as ev:
        found, _, x = restart(population_cost(prob, runs, ev, {}), start, kind="box", sigma0=SIGMA0, cap=cap,
                              seed=int(rng.integers(1, 2**31 - 1)))
    best = float(record["cost"])
    verdict = "confirmed" if found["best"] >= best * (1 - AGREEMENT) else "beaten"
    # Its best point (box units) and history: a beaten search continues from them
    # (``ipmj.tuning.continuation``).
    out = {**found, "x": [float(v) for v in x], "verdict": verdict, "recorded_best": best,
           "wall_s": round(time.perf_counter() - t0, 3)}
    if progress:
        progress(f"{family}/{configuration}/{task}: box restart {found['best']:.6g} after {found['evaluations']} "
                 f"evaluations against the best {best:.6g}: {verdict} ({out['wall_s']:.0f} s)")
    return out


def check_index(record: dict[str, Any]) -> int:
    """How many checks of ``record``'s search ran before: its ``check`` and ``earlier_checks``,
    and, for a continued search, the check it continued from and that one's earlier ones.
    Check ``k`` runs from its own stream (``_check_seed``): each check is a fresh box restart."""
    n = len(record.get("earlier_checks", [])) + (1 if record.get("check") else 0)
    if "continued" in record:
        n += 1 + len(record["continued"].get("earlier_checks", []))
    return n


def _check_seed(seed: int, family: str, configuration: str, task: str, index: int = 0) -> np.random.Generator:
    # The search's own seed sequence, one entry longer (another stream of the same search); a
    # later check (``index`` > 0) one more: another box restart again.
    own = search_generator(seed, family, configuration, task).bit_generator.seed_seq.entropy
    return np.random.default_rng([*own, CHECK_STREAM] + ([index] if index else []))


def main(argv: list[str] | None = None) -> int:
    """``python -m ipmj.tuning.check FILE [--searches F/C/T ...] [--jobs N]``: check the
    searches of a gains file that need it (or those named), writing each verdict into it."""
    ap = argparse.ArgumentParser(prog="python -m ipmj.tuning.check", description=__doc__.splitlines()[0])
    ap.add_argument("file", help="a gains file of ipmj tune (ipmj/tuned_gains.json, ipmj/tunes/tune_S.json)")
    ap.add_argument("--searches", nargs="+", metavar="F/C/T", default=None,
                    help="the searches to check, family/configuration/task (default: every one that needs it)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    ap.add_argument("--cap", type=int, default=None, metavar="N",
                    help="most evaluations of each check (default: check_cap, which lets it be a full test; "
                         "a smaller cap may decide nothing)")
    ap.add_argument("--continue", dest="resume", action="store_true",
                    help="continue each search its check beats (from the check's point), or that did not converge "
                         "and its check confirms, under the rule (ipmj.tuning.continuation), and write the "
                         "continued search in its place")
    args = ap.parse_args(argv)
    path = Path(args.file)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        ap.error(f"cannot read {path}: {exc}")
    seed = int(data.get("cost", {}).get("seed", 0))
    records = {f"{f}/{c}/{t}": r for f, by_c in data.get("search", {}).items() for c, by_t in by_c.items()
               for t, r in by_t.items()}
    names = args.searches or [k for k, r in records.items() if needs_check(r) and "same_problem_as" not in r]
    unknown = [k for k in names if k not in records]
    if unknown:
        ap.error(f"{path} has no search {', '.join(unknown)}; it has {', '.join(sorted(records))}")
    command = "python -m ipmj.tuning.check " + shlex.join(argv if argv is not None else sys.argv[1:])
    for name in names:
        f, c, t = name.split("/")
        old = records[name].get("check")
        if args.resume and not old and own_box_confirms(records[name], record_dimension(records[name])):
            # Only its budget ran out: its own box restart confirmed its best; it goes on, unchecked.
            from ipmj.tuning.continuation import continue_search

            continued = continue_search(f, c, t, records[name], data["gains"][f][c][t], seed=seed, jobs=args.jobs,
                                        progress=print)
            continued["continued"]["command"] = command
            data["search"][f][c][t] = records[name] = continued
            data["gains"][f][c][t] = continued.pop("gains")
            write(data, path)
            continue
        waiting = old and "x" in old and (old.get("verdict") == "beaten" or (
            old.get("verdict") == "confirmed" and records[name].get("ended") == "not converged"))
        if args.resume and waiting:
            entry = old  # its point is recorded: continue from it
        else:
            entry = check_search(f, c, t, records[name], seed=seed, jobs=args.jobs, cap=args.cap,
                                 index=check_index(records[name]), progress=print)
            entry["command"] = command
            if "check" in records[name]:
                records[name].setdefault("earlier_checks", []).append(records[name].pop("check"))
            records[name]["check"] = entry
        completes(records[name])
        unfinished = entry["verdict"] == "confirmed" and records[name].get("ended") == "not converged"
        if args.resume and (entry["verdict"] == "beaten" or unfinished):
            from ipmj.tuning.continuation import continue_search

            gains = data["gains"][f][c][t]
            continued = continue_search(f, c, t, records[name], gains, seed=seed, jobs=args.jobs, progress=print)
            continued["continued"]["command"] = command
            data["search"][f][c][t] = records[name] = continued
            data["gains"][f][c][t] = continued.pop("gains")
        for alias in [k for k, r in records.items() if r.get("same_problem_as") == name]:
            fa, ca, ta = alias.split("/")
            if "continued" in records[name]:  # the same search, continued: shared again
                data["search"][fa][ca][ta] = records[alias] = {**records[name], "same_problem_as": name}
                data["gains"][fa][ca][ta] = data["gains"][f][c][t]
                continue
            records[alias]["check"] = entry
            if "earlier_checks" in records[name]:
                records[alias]["earlier_checks"] = records[name]["earlier_checks"]  # the same search, shared (ipmj.tuning.driver.tune_all)
        write(data, path)  # after each: a long run keeps what it found
    print(f"{len(names)} searches checked in {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
