"""CMA-ES with restarts, and the convergence rule of a search (issue 14, item 2).

``search`` minimises a cost over the box ``[0, UNIT]^n`` (``ipmj.tuning.problems``) with
CMA-ES (the ``cma`` package, ask/tell, its default population ``4 + 3 ln n``, bounds by its
boundary transformation). The first restart starts from the documented initial guess with the
step size ``SIGMA0`` (a fifth of the box: a global search); every later one from the best point
found so far moved by a normal step of ``START_SPREAD`` in every coordinate (from the search's
seeded ``numpy.random.Generator``, which also seeds each restart's CMA-ES), with the small step
size ``RESTART_SIGMA``: a local search from a different start, which tests whether searching
on around the best would still improve it (what made the earlier tunes' comparisons unfair).
It checks a local optimum, not a global one. Why these steps (measured on the upright
searches): along random lines through the best the cost is smooth at 0.1 box units for the
hybrid's balance and a sharp cusp for PID's velocity loop (+15% at 0.05 units: a settling time
trading one peak for another); restarts from random starts stalled 1.2 to 3 times above the
best, and restarts moved by 0.3 with a step of 0.4 (whose first generations lie about
``0.4 sqrt(n)`` = 1.5 box units away) stalled 9-29% above the best of the hybrid's balance.

Convergence, as the issue states it:

- a restart has *stalled* when its best cost improved by less than ``STALL_TOLERANCE``
  (0.1%) over its last ``STALL_WINDOW`` (30%) of its evaluations (checked after each
  generation, from ``MIN_GENERATIONS`` generations on: tested from 30 on, PID's upright
  velocity search stalled at 0.741 and its next restart went on to 0.667); it then stops;
- a search has *converged* (``has_converged``) when its own best improved by less than 0.1%
  over its last 30% of evaluations (all restarts together: what its convergence curve shows)
  and another restart that has stalled agrees with the best restart within ``AGREEMENT`` (1%)
  of the best. (The best restart itself may have been cut off at a cap: whether the best still
  moves is the first clause's question. Requiring it to have stalled too left searches whose
  four later restarts all stalled within 0.3% of a best that had not moved for half the
  search "not converged".) It then stops; else another restart runs, until ``restarts``
  restarts or ``evaluations`` cost evaluations (the caps: then ``converged`` is false). The
  first restart may use at most half of the evaluations, so that a second always has room;
- and, since issue 32, the best has survived a *box restart* (``confirmed``): restarts started
  near the best re-find whatever is there, a plateau too, and agree with it (seed 5's LQR
  hanging searches did: ``ipmj/tunes/README.md``). So once
  the two clauses above hold, one restart starts from a point drawn uniformly over the whole
  box, with the first restart's step size ``SIGMA0`` and its cap. If it stalls no more than
  ``AGREEMENT`` below the best, the best stands and the search has converged; if it finds a
  better point, that point is the best and the local restarts go on around it until two
  agree again (a box restart before the search came within 1% of its final best confirms
  nothing: then another one runs), until the caps.
- A box restart is a test only if it runs as long as CMA-ES itself would before calling a
  search stagnant: its stall test starts at ``box_generations`` (CMA-ES's ``tolstagnation``,
  ``100 + 100 n^1.5 / popsize`` generations: 416 for the hybrid's 10 parameters). From 60, as
  the other restarts, the hybrid's hanging position box restarts of tunes 1 and 5 stalled at
  0.367 after 600 evaluations, and "confirmed" 0.3405 and 0.3403 that restarts of 3830-4550
  evaluations beat at 0.2999-0.3095 (``ipmj/tunes/pending/README.md``). A box restart that
  stopped sooner confirms only a best it reached itself (``full_test``).

Each restart's record says how it started (``kind``: ``initial``, ``local`` or ``box``,
``restart_kind`` reads older records) and CMA-ES's largest step at its stop (``step_end``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ipmj.tuning.problems import UNIT

__all__ = [
    "STALL_WINDOW", "STALL_TOLERANCE", "AGREEMENT", "MIN_GENERATIONS", "CAP_GENERATIONS", "CAP_DIMENSION", "SIGMA0",
    "RESTART_SIGMA", "START_SPREAD", "MAX_RESTARTS", "RESTART_KINDS",
    "HISTORY_POINTS", "popsize", "default_evaluations", "box_generations", "full_test", "stalled", "agreeing", "restart_kind", "confirmed", "locally_converged",
    "has_converged", "restart", "search", "decimate", "undecimate",
]

#: Fraction of a restart's evaluations over which its best must still improve.
STALL_WINDOW = 0.3
#: Relative improvement of the best over that window below which a restart has stalled.
STALL_TOLERANCE = 1e-3
#: Relative difference of two restarts' bests within which they agree.
AGREEMENT = 0.01
#: Generations a restart runs before its stall is tested (the window then spans >= 18).
MIN_GENERATIONS = 60
#: Initial step size of CMA-ES in box units (the box is UNIT = 10 wide: a fifth of it).
SIGMA0 = 2.0
#: Standard deviation of the move of a later restart's start from the best so far, box units
#: (0.5% of the box: a factor of 1.05 on a gain of four decades' range).
START_SPREAD = 0.05
#: Initial step size of the later restarts, box units.
RESTART_SIGMA = 0.05
#: Most restarts of a search (the hybrid's upright velocity search agreed at its 15th: its
#: landscape is rugged, ``ipmj.tuning``).
MAX_RESTARTS = 16
#: How a restart starts: from the initial guess, near the best so far, or anywhere in the box.
RESTART_KINDS = ("initial", "local", "box")
#: Most points of a recorded best-so-far history.
HISTORY_POINTS = 300


def popsize(dimension: int) -> int:
    """CMA-ES's default population, ``4 + floor(3 ln n)``."""
    return 4 + int(3 * math.log(dimension))


#: Generations of the default cap of a search of up to ``CAP_DIMENSION`` parameters
#: (``default_evaluations``).
CAP_GENERATIONS = 500
#: Dimension beyond which the cap grows as the dimension squared.
CAP_DIMENSION = 6


def default_evaluations(dimension: int) -> int:
    """The default cap of cost evaluations of a search of ``dimension`` parameters:
    ``CAP_GENERATIONS`` generations of the default population, times ``(dimension /
    CAP_DIMENSION)^2`` beyond ``CAP_DIMENSION`` parameters. CMA-ES learns its covariance in
    about ``n^2 / ln n`` generations of its ``~3 ln n`` population: in evaluations, as ``n^2``
    (at 500 generations the hybrid's 15-parameter upright balance search was still lowering
    its best by 9% a restart; its upright velocity search agreed after 24504 evaluations).
    The hybrid's 15 parameters get 37500, its 10 get 13888; up to 6, room for four restarts
    that stall at ``MIN_GENERATIONS`` (``ipmj.tuning``: how this was sized)."""
    return int(popsize(dimension) * CAP_GENERATIONS * max(1.0, (dimension / CAP_DIMENSION) ** 2))


def box_generations(dimension: int) -> int:
    """Generations a box restart of ``dimension`` parameters runs before its stall is tested:
    CMA-ES's own stagnation horizon, ``int(100 + 100 n^1.5 / popsize(n))`` (module docstring)."""
    return int(100 + 100 * dimension ** 1.5 / popsize(dimension))


def full_test(record: dict[str, Any], dimension: int) -> bool:
    """Whether a restart record ran as a full test of the best: for ``box_generations``, or
    until CMA-ES's own stop (not the stall test, nor a cap, before them)."""
    return record["generations"] >= box_generations(dimension) or str(record.get("stop", "")).startswith("cma:")


def stalled(history: Sequence[float], *, window: float = STALL_WINDOW, tolerance: float = STALL_TOLERANCE) -> bool:
    """Whether the best-so-far ``history`` (one entry per evaluation, non-increasing) improved
    by less than ``tolerance`` (relative) over its last ``window`` of evaluations."""
    n = len(history)
    m = math.ceil(window * n)
    if n < 2 or m >= n:
        return False
    before, end = float(history[n - m - 1]), float(history[-1])
    return before - end < tolerance * abs(before)


def agreeing(restarts: Sequence[dict[str, Any]], *, tolerance: float = AGREEMENT) -> bool:
    """Whether another restart that has stalled (``{"best", "stalled"}`` records) has a best
    within ``tolerance`` (relative) of the best restart's (module docstring)."""
    if len(restarts) < 2:
        return False
    order = sorted(range(len(restarts)), key=lambda i: restarts[i]["best"])
    best = restarts[order[0]]
    return any(restarts[i]["stalled"] and abs(restarts[i]["best"] - best["best"]) <= tolerance * abs(best["best"])
               for i in order[1:])


def restart_kind(record: dict[str, Any]) -> str:
    """One of ``RESTART_KINDS`` for a restart record (its ``kind``; records written before it
    existed say it in ``start``)."""
    kind = record.get("kind")
    if kind in RESTART_KINDS:
        return kind
    start = str(record.get("start", ""))
    return "initial" if start == "initial guess" else "box" if start.startswith("uniform") else "local"


def confirmed(restarts: Sequence[dict[str, Any]], *, dimension: int, tolerance: float = AGREEMENT) -> bool:
    """Whether a box restart (``restart_kind``) ran once the search was within ``tolerance``
    of its final best (the best so far then, that restart's own included, was within it), and
    either reached that best itself or ran as a full test (``full_test``, for a search of
    ``dimension`` parameters). A box restart that found a far better point confirms the point
    it found, not the one before."""
    if not restarts:
        return False
    final = min(r["best"] for r in restarts)
    so_far = math.inf
    for r in restarts:
        so_far = min(so_far, r["best"])
        if restart_kind(r) == "box" and so_far - final <= tolerance * abs(final) and (
                r["best"] - final <= tolerance * abs(final) or full_test(r, dimension)):
            return True
    return False


def locally_converged(restarts: Sequence[dict[str, Any]], history: Sequence[float]) -> bool:
    """The rule before issue 32: the search's best-so-far ``history`` stalled and two of its
    ``restarts`` agree (``agreeing``). Restarts near a plateau pass it too (module docstring)."""
    return agreeing(restarts) and stalled(history)


def has_converged(restarts: Sequence[dict[str, Any]], history: Sequence[float], *, dimension: int) -> bool:
    """The rule for a search (module docstring): its own best-so-far ``history`` (one entry per
    evaluation, over all its restarts) improved by less than ``STALL_TOLERANCE`` over its last
    ``STALL_WINDOW`` of evaluations, two of its ``restarts`` agree (``agreeing``), and a box
    restart since the best did not beat it (``confirmed``; ``dimension``: the search's parameters)."""
    return locally_converged(restarts, history) and confirmed(restarts, dimension=dimension)


def decimate(history: Sequence[float], offset: int = 0, points: int = HISTORY_POINTS) -> list[list[float]]:
    """A best-so-far ``history`` as ``[evaluation, best]`` pairs (evaluations counted from
    ``offset + 1``): every evaluation where the best improved, and the last one, thinned evenly
    to at most ``points`` (the first and the last kept)."""
    keep = [i for i in range(len(history)) if i == 0 or history[i] < history[i - 1]]
    if keep[-1] != len(history) - 1:
        keep.append(len(history) - 1)
    if len(keep) > points:
        picks = np.unique(np.round(np.linspace(0, len(keep) - 1, points)).astype(int))
        keep = [keep[i] for i in picks]
    return [[offset + i + 1, float(history[i])] for i in keep]


def undecimate(pairs: Sequence[Sequence[float]], evaluations: int) -> list[float]:
    """A best-so-far history of ``evaluations`` entries (one per evaluation) from its
    ``decimate`` pairs: the best recorded at or before each evaluation (where the record was
    thinned, improvements between its points show at the next one: the stall test then sees the
    search as less stalled than it was, never more)."""
    out: list[float] = []
    marks = sorted((int(e), float(b)) for e, b in pairs)
    j, current = 0, math.inf
    for i in range(1, evaluations + 1):
        while j < len(marks) and marks[j][0] <= i:
            current = min(current, marks[j][1])
            j += 1
        out.append(current if math.isfinite(current) else (marks[0][1] if marks else math.inf))
    return out


#: What a restart record's ``start`` says of each kind.
_START_TEXT = {"initial": "initial guess", "box": "uniform over the box",
               "local": f"best so far + N(0, {START_SPREAD}^2) per coordinate"}


def restart(cost: Callable[[list[np.ndarray]], list[float]], start: np.ndarray, *, kind: str, sigma0: float,
            cap: int, seed: int, offset: int = 0) -> tuple[dict[str, Any], list[float], np.ndarray]:
    """One CMA-ES restart from ``start`` (shape (n,), n >= 2) with step size ``sigma0`` (box
    units), CMA-ES seeded with ``seed``, until it stalls (tested from ``MIN_GENERATIONS`` on, a
    box restart's from ``box_generations``), CMA-ES stops or ``cap`` evaluations.

    Returns its record (``kind``, start, step sizes, seed, population, generations,
    evaluations, best, stall, stop, its best-so-far history decimated with evaluations
    counted from ``offset + 1``), its best-so-far history (one entry per evaluation) and its
    best point (n,)."""
    import cma

    lam = popsize(len(start))
    es = cma.CMAEvolutionStrategy(np.asarray(start, dtype=float).tolist(), sigma0, {
        "seed": seed, "bounds": [0.0, UNIT], "popsize": lam, "verbose": -9, "maxfevals": math.inf,
        "tolfun": 0.0, "tolfunhist": 0.0, "tolx": 1e-9, "tolflatfitness": 10})
    own: list[float] = []
    best_x = np.asarray(start, dtype=float)
    generations, why = 0, "cap"
    min_generations = box_generations(len(start)) if kind == "box" else MIN_GENERATIONS
    while len(own) + lam <= cap:
        xs = es.ask()
        fs = [float(f) for f in cost([np.asarray(x) for x in xs])]
        es.tell(xs, fs)
        generations += 1
        for x, f in zip(xs, fs):
            if not own or f < own[-1]:
                best_x = np.asarray(x, dtype=float)
            own.append(min(f, own[-1]) if own else f)
        if generations >= min_generations and stalled(own):
            why = "stalled"
            break
        stop = {k: v for k, v in es.stop().items() if k != "maxfevals"}
        if stop:
            why = "cma: " + ", ".join(sorted(stop))
            break
    record = {"kind": kind, "start": _START_TEXT[kind], "sigma0": sigma0, "seed": seed, "popsize": lam,
              "generations": generations, "evaluations": len(own),
              # CMA-ES's largest step at the stop, box units (its step size times the widest
              # axis of its covariance): it contracts in a basin, not on a plateau.
              "step_end": float(max(es.result.stds)) if generations else None,
              "best": own[-1] if own else math.inf, "stalled": bool(own) and stalled(own) and
              generations >= min_generations, "min_generations": min_generations, "stop": why,
              "history": decimate(own, offset=offset) if own else []}
    return record, own, best_x


def search(cost: Callable[[list[np.ndarray]], list[float]], x0: np.ndarray, rng: np.random.Generator, *,
           evaluations: int, restarts: int = MAX_RESTARTS,
           progress: Callable[[str], None] | None = None, prior: dict[str, Any] | None = None) -> dict[str, Any]:
    """Minimise ``cost`` (points of [0, UNIT]^n -> costs, a population at a time) from ``x0``.

    ``prior`` continues a search that stopped: ``{"restarts", "history", "x", "best",
    "first_cap"}``, its restart records, its best-so-far per evaluation, its best point and
    cost, and its first restart's cap (``ipmj.tuning.check`` continues a search whose check beat
    it); ``evaluations`` and ``restarts`` then count those too.

    Returns ``{"x", "best", "converged", "evaluations", "restarts": [...], "history"}``:
    the best point (n,) and cost, the convergence flag (module docstring), the evaluations used,
    per restart its record (``restart``), and the search's decimated best-so-far history.
    """
    if len(x0) == 1:  # cma cannot search one dimension: a second coordinate that cost never sees
        result = search(lambda xs: cost([x[:1] for x in xs]), np.array([x0[0], 0.5 * UNIT]), rng,
                        evaluations=evaluations, restarts=restarts, progress=progress)
        return {**result, "x": result["x"][:1]}
    n = len(x0)
    lam = popsize(n)
    history: list[float] = list(prior["history"]) if prior else []
    records: list[dict[str, Any]] = [dict(r) for r in prior["restarts"]] if prior else []
    best_x, best = (np.asarray(prior["x"], dtype=float), float(prior["best"])) if prior else \
        (np.asarray(x0, dtype=float), math.inf)
    converged = False
    first_cap = prior["first_cap"] if prior else None
    for r in range(len(records), restarts):
        room = evaluations - len(history)
        if room < lam:  # no room for one more generation
            break
        # A box restart once the local rule holds without one since the best (module docstring).
        kind = "initial" if r == 0 else "box" if locally_converged(records, history) else "local"
        if kind == "initial":
            cap = first_cap = max(lam, room // 2)
            start = np.asarray(x0, dtype=float)
        elif kind == "box":
            cap = min(room, first_cap)
            start = rng.uniform(0.0, UNIT, n)
        else:
            cap = room
            start = np.clip(best_x + START_SPREAD * rng.standard_normal(n), 0.0, UNIT)
        seed = int(rng.integers(1, 2**31 - 1))
        record, own, x = restart(cost, start, kind=kind, sigma0=RESTART_SIGMA if kind == "local" else SIGMA0,
                                 cap=cap, seed=seed, offset=len(history))
        if own and own[-1] < best:
            best, best_x = own[-1], x
        before = history[-1] if history else math.inf
        history.extend(min(f, before) for f in own)
        records.append(record)
        if progress:
            progress(f"  restart {r + 1} ({kind}): best {record['best']:.6g} after {record['evaluations']} "
                     f"evaluations ({record['stop']})")
        if has_converged(records, history, dimension=n):
            converged = True
            break
    return {"x": best_x, "best": best, "converged": converged, "evaluations": len(history), "restarts": records,
            "history": decimate(history) if history else []}
