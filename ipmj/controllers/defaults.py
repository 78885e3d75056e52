"""Every value the paper leaves open, in one place.

The paper gives PID gains (Tables II, III), Q, R and a reported K, and nothing else. What the
testbed needs beyond those is chosen here (or, for the details of each part, in the dataclass
of defaults of that part's module, referenced below) and documented with its reason:

- fuzzy PI+D (``ipmj.controllers.fuzzy.FuzzyDefaults``): seven terms on normalised universes
  [-1, 1], breakpoints every 0.25 (trapezoid shoulders, triangles inside), the
  MacVicar-Whelan diagonal rule table, Mamdani min/max, centroid; the scaling factors below;
- adaptive PID (``ipmj.controllers.mrac``): the reference model and the adaptation gains below;
- derivative filter of every PID: ``ipmj.controllers.pid.DERIVATIVE_FILTER_TIME`` (10 ms,
  Simulink's default N = 100 1/s);
- noise and steps: ``ipmj.disturbances.PAPER_NOISE``, ``ipmj.references.TASKS``.
"""

from __future__ import annotations

import functools

from ipmj.controllers.fuzzy import DEFAULTS as FUZZY_DEFAULTS
from ipmj.controllers.fuzzy import CompiledFuzzyInference

__all__ = ["FUZZY_SCALING", "MRAC_ADAPTATION", "shared_inference"]

#: Input and output scaling factors of every fuzzy loop in the ``paper`` gain set (see
#: FuzzyDefaults for why: the universe edge is a 20 N action, about 1.5 (M+m) g).
FUZZY_SCALING = {
    "pi_scale": FUZZY_DEFAULTS.pi_scale,
    "de_scale": FUZZY_DEFAULTS.de_scale,
    "output_scale": FUZZY_DEFAULTS.output_scale,
}

#: MIT-rule adaptation gains of every adaptive loop in the ``paper`` gain set. Small: the
#: adaptation is meant to trim the PID over tens of seconds, not to fight it (the reference
#: model and the normalisation are ``ipmj.controllers.mrac``'s defaults).
MRAC_ADAPTATION = {"gamma_p": 0.05, "gamma_i": 0.05, "gamma_d": 0.05, "gamma_feedback": 0.05}


@functools.lru_cache(maxsize=1)
def shared_inference() -> CompiledFuzzyInference:
    """One compiled evaluator of the default rule base, shared by every fuzzy loop (it is
    stateless, and building it once keeps controller construction cheap)."""
    return CompiledFuzzyInference()
