"""Why a run ends at a tick: the same words for both engines of ``ipmj.loop.simulation`` (``Run.reason``)."""

from __future__ import annotations

__all__ = ["nonfinite_state", "angle_beyond", "cart_beyond", "nonfinite_force"]


def nonfinite_state(state: list[float]) -> str:
    """A state (4 numbers) with a NaN or an infinity."""
    return f"non-finite state {state}"


def angle_beyond(theta: float, limit: float) -> str:
    """The pendulum past the angle limit (rad)."""
    return f"pendulum angle {theta:.4g} rad beyond the limit of +-{limit:.4g} rad"


def cart_beyond(x: float, limit: float) -> str:
    """The cart past the track limit (m)."""
    return f"cart at x = {x:.4g} m beyond the track limit of +-{limit:.4g} m"


def nonfinite_force(u: float) -> str:
    """The controller's force (N) is not finite."""
    return f"controller returned a non-finite force {u!r}"
