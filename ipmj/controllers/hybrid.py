"""The paper's hybrid controller, equation (20): the fuzzy PI+D plus the adaptive PID.

``U = u_fuzzy(k) + u_adaptive_PID``, on one loop. For section VI.B there is one hybrid loop
per output (angle and position), joined like the PID loops (``ipmj.controllers.pid.LoopSum``).
"""

from __future__ import annotations

from ipmj.controllers.base import ControllerBase

__all__ = ["HybridLoop"]


class HybridLoop(ControllerBase):
    """One loop of equation (20): ``u = fuzzy.step(r, y) + adaptive.step(r, y)``.

    Args:
        fuzzy: a ``FuzzyPIDController`` on the loop's output.
        adaptive: an ``AdaptivePID`` (MIT-rule model-reference adaptive PID) on the same output.
        name: identifier.
    """

    def __init__(self, fuzzy, adaptive, *, name: str = "hybrid") -> None:
        if fuzzy.output_index != adaptive.output_index:
            raise ValueError(
                f"fuzzy and adaptive parts must measure the same output, got indices "
                f"{fuzzy.output_index} and {adaptive.output_index}"
            )
        self.fuzzy, self.adaptive = fuzzy, adaptive
        self.output_index = fuzzy.output_index
        self.name = name
        self.signal_names = tuple(fuzzy.signal_names) + tuple(adaptive.signal_names)
        self.reset()

    def reset(self) -> None:
        self.fuzzy.reset()
        self.adaptive.reset()

    def step(self, reference: float, measured: float) -> float:
        return self.fuzzy.step(reference, measured) + self.adaptive.step(reference, measured)

    def __call__(self, t, state, reference) -> float:
        return self.step(reference, state[self.output_index])

    def signals(self) -> tuple[float, ...]:
        return tuple(self.fuzzy.signals()) + tuple(self.adaptive.signals())

    def sample_times(self) -> tuple[float, ...]:
        return tuple(self.fuzzy.sample_times()) + tuple(self.adaptive.sample_times())

    def describe(self) -> dict:
        return {"name": self.name, "fuzzy": self.fuzzy.describe(), "adaptive": self.adaptive.describe()}
