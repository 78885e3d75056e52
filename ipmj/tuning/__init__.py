"""The ``tuned`` gain sets: one search per family, configuration and task, the same for all.

Each search (``tune_one``) minimises one robust cost with CMA-ES and restarts until it has
converged or reaches its caps; ``ipmj tune`` runs them all (``tune_all``) and writes the gains
file. The parts, one module each:

- ``ipmj.tuning.problems``: the free parameters of each family, their bounds and the initial
  guess (from the LQR gain of the configuration's linearisation). Every free parameter is
  searched, in log space within bounds: PID kp, ki, kd per channel; LQR the four weights of Q
  (R fixed at 1.5: only Q/R matters); MRAC the PID gains, the four adaptation gains and the
  reference model (its damping and its settling time, at most half the tuning horizon: the MIT
  rule drives the loop toward the reference model, which must have settled where the cost
  still looks) per channel; fuzzy kp, ki, kd and the output scale (the input
  scales tied as 1/output scale: they are redundant with the gains); hybrid the fuzzy part's,
  and the adaptive part's adaptation gains and reference model, its kp, ki, kd being the fuzzy
  part's (equation 20). On an angle channel (reference 0) the three feed-forward adaptation
  gains act on nothing and are not searched.
- ``ipmj.tuning.cost``: the cost of a candidate: the mean over the paper's conditions of the
  task (nominal, disturbance over 3 seeds, the section's parameter variation) of a run cost
  made of what the verdicts compare (settling time and overshoot of the tracked output; for
  VI.B also the pendulum angle's settling time) and an ITAE term that shapes the landscape;
  falls are a large, graded penalty. Every tuning run has the hard actuator limit
  ``ipmj.plant.parameters.ACTUATOR_LIMIT`` (20 N, saturated in the plant, the same for every family),
  and is 4 s (VI.A's loops on the hanging cart) or 6 s (the rest) long (``horizon_for``). The
  swing-up (``--tasks swingup``, upright only, its own controllers only: ``energy``) is VI.B's
  conditions and costs the swing-up time plus the energy error's ITAE, in 8 s runs.
- ``ipmj.tuning.search``: CMA-ES (``cma``) with its default population ``4 + 3 ln n``; the
  first restart from the initial guess with a step of a fifth of the box, every later one from
  the best point so far moved by a small random step, with a small step size (a local search
  from a different start: it checks that searching on around the best would not improve it,
  a local optimum, not a global one); and the convergence rule: a restart stops when its best
  improved by less than 0.1% over its last 30% of evaluations (after at least 60
  generations); a search has converged when its own best improved by less than 0.1% over its
  last 30% of evaluations, another restart that stalled agrees with the best within 1%, and
  a restart from a uniform point of the whole box (the first restart's step size) did not
  beat the best by more than 1% (issue 32: local restarts agree with a plateau as readily as
  with an optimum). Caps: ``--restarts`` (16) and ``--budget`` evaluations per search (default
  ``default_evaluations(n)``: 500 generations of the default population, times (n / 6)^2
  beyond six parameters, as CMA-ES's covariance learning grows: 37500 evaluations for the
  hybrid's 15, 13888 for its 10).
- ``ipmj.tuning.driver``: the searches, their evaluations in parallel (a CMA-ES population's
  runs over ``--jobs`` processes, or the Ray backend, each worker's share stepped together in
  one MuJoCo model: ``ipmj.loop.simulation.simulate_batch``, the same runs bit for bit, at a higher
  throughput than one run at a time: ``benchmarks/bench_batch.py``), the gains file and ``merge``.
- ``ipmj.tuning.neighbourhood``: how sharp an optimum is (its cost on random lines through
  the best): whether a search that does not converge sits on a spike no restart can re-find
  (the spike rule: such a search is done, and its record says ``ended: "spike"``).

The gains file (``ipmj tune`` writes ``./tuned_gains.json``; the shipped
``ipmj/tuned_gains.json`` is only ever read; ``ipmj run --tuned-gains FILE`` uses another)
holds the gains (``ipmj.gains.sets.parse_tuned_gains``) and per search its record: ``converged``,
the evaluations and runs used, the caps, every restart (start, seed, best, stall, history) and
the best-so-far history (``ipmj.experiments.convergence`` draws it). Identical problems are
searched once and share the result (``same_problem_as``).

Order and size: the primary tables' families (hybrid, LQR, PID) on their primary
configurations (VI.A hanging: position and velocity; VI.B upright: balance) come first, then
their other combinations, then MRAC's and fuzzy's (``order``); ``--controllers`` tunes fewer.

How the shipped file was made: hybrid, LQR and PID are one plain ``ipmj tune --jobs 2`` of
theirs; all 18 searches converged at the default caps, the hybrid's taking longest (its upright
velocity search most of all: its landscape is rugged). MRAC's and fuzzy's twelve searches
followed, one ``--merge`` each (the file's ``merges``; a search's seed depends on its
combination alone, so this is what one command of all five gives); the file records each
search's wall time and whether it converged (``ipmj.experiments.tuning_report`` reports them).
The swing-up's energy controller followed (issue 47), one ``--merge`` of ``--controllers energy
--configurations upright --tasks swingup`` with ``--budget 20000`` (the default cap ends before
its box restart). Each worker's share of a generation's runs is stepped together in one MuJoCo
model (``ipmj.loop.simulation.simulate_batch``: the same runs, bit for bit, at a higher throughput than one
run at a time, ``benchmarks/bench_batch.py``).

It may import the plant, the paper, the controllers, the problem, the gains, the indices,
``ipmj.runs`` and ``ipmj.files``; never ``ipmj.experiments``.
"""

from ipmj.tuning.cost import (
    HORIZONS, INFEASIBLE, ITAE_WEIGHT, NOISE_SEEDS, NOT_SETTLED_PENALTY, OVERSHOOT_WEIGHT, TUNING_HORIZON,
    conditions_for, horizon_for, run_cost, tuning_runs,
)
from ipmj.tuning.driver import (
    BACKENDS, PRIMARY, TUNED_FAMILIES, Evaluations, merge, order, tune_all, tune_one, write,
)
from ipmj.tuning.problems import Parameter, TuningProblem, problem
from ipmj.tuning.search import (
    MAX_RESTARTS, agreeing, confirmed, default_evaluations, has_converged, locally_converged, restart_kind, search,
    stalled, box_generations, full_test,
)

__all__ = [
    "TuningProblem", "Parameter", "problem", "run_cost", "tuning_runs", "conditions_for", "tune_one", "tune_all",
    "merge", "write", "order", "Evaluations", "BACKENDS", "PRIMARY", "TUNED_FAMILIES", "search", "stalled",
    "has_converged", "locally_converged", "confirmed", "restart_kind", "box_generations", "full_test",
    "agreeing", "default_evaluations", "MAX_RESTARTS", "OVERSHOOT_WEIGHT", "ITAE_WEIGHT", "NOT_SETTLED_PENALTY",
    "INFEASIBLE", "TUNING_HORIZON", "HORIZONS", "horizon_for", "NOISE_SEEDS",
]
