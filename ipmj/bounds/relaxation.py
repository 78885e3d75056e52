"""Lower bounds on the settling time: relaxations that no controller can beat.

Both rest on the horizontal momentum of cart and pendulum, ``P = (M + m) xc_dot`` (``xc``: the
centre of mass), which only the cart's force changes: ``dP/dt = F - b x_dot`` and, without
cart damping (``b = 0``), ``|dP/dt| <= F_max``. The hinge's torque and damping are internal to
the pair and leave ``P`` alone. With cart damping no bound is given (its force can brake and
push, and nothing here bounds it).

- **A step in cart position** (``position``, ``balance``). The cart is at most ``d = m l /
  (M + m)`` (times ``sin`` of the fall limit, capped at 1) from the centre of mass. To be in the
  band at ``T`` and stay there, ``xc`` must reach ``r - w - d`` at ``T`` (``w``: the band's
  half-width) and never pass ``r + w + d`` after. The centre of mass is a double integrator
  with ``|xc_ddot| <= A = F_max / (M + m)``; the least time from rest to a point ``x >= a``
  from which it can still stop before ``b`` is ``sqrt(2 a / A)`` when ``2 a <= b`` (it need
  not brake), else ``(2 sqrt(A b) - sqrt(2 A (b - a))) / A`` (full push to ``sqrt(A b)``,
  full brake to the speed that stops it at ``b``). The record checks the band only for the
  ``hold`` after ``T``, so the relaxation asks no more: ``xc <= b`` over ``[T, T + hold]``.
  Fully braking from ``T``, a speed ``v`` at ``a`` peaks at ``a + v^2 / (2 A)`` if it stops
  within the hold, else at ``a + v hold - A hold^2 / 2``; so the speed at ``a`` is at most
  ``v_b = sqrt(2 A (b - a))`` if ``v_b <= A hold``, else ``(b - a) / hold + A hold / 2``; and
  the least time to ``a`` arriving no faster than ``v_b`` is ``sqrt(2 a / A)`` where ``sqrt(2
  a A) <= v_b``, else ``(sqrt(2 v_b^2 + 4 a A) - v_b) / A`` (push, then brake to ``v_b``).
  With a hold long enough to stop in (``v_b <= A hold``) this is the formula above. (On the
  upright cart the program also ends at rest, which only constrains it more: the bound holds.)
- **A step in cart velocity** (``velocity``). Momentum alone does not bound the cart's speed:
  the pendulum can push back on the cart. Energy adds what does. With ``v`` the largest cart
  speed up to ``t``, the work done is at most ``F_max t v``, and the kinetic energy at most that
  plus what the pendulum can release falling to its limit, ``E0 = m g l (1 - cos limit)`` on
  the upright cart, 0 on the hanging one (it starts at its lowest). Writing ``P = M x_dot + m
  u`` (``u``: the bob's horizontal speed) and ``1/2 M x_dot^2 + 1/2 m u^2 <= F_max t v + E0``
  with ``|P| <= F_max t`` gives ``x_dot <= s / M + sqrt(m (M + m) s^2 + 2 m M (M + m) E0) /
  (M (M + m))`` at ``s = F_max t``: to reach the band's edge ``v* = r - w``, ``s >= (M + m) v*
  - sqrt(m (M + m) v*^2 + 2 m E0)``.

- **The swing-up** (``swingup``). The pendulum's own energy above its lowest, ``e = 1/2 I
  q_dot^2 + m g l (1 + cos q)`` (``I = m l^2 + J`` about the hinge), starts at 0 and must reach
  ``e* = m g l (1 + cos w)`` by the time the angle is in its band ``w``. Only the cart's
  acceleration feeds it: ``e_dot = -m l cos q q_dot x_ddot - c q_dot^2 <= m l |x_ddot| |q_dot|``,
  with ``|q_dot| <= s = sqrt(2 e / I)``. From the equations of motion, with ``det = (M + m) I -
  m^2 l^2 cos^2 q >= M I``, ``|x_ddot| <= (F_max + m l s^2) / M + m l (m g l / 2 + c s) / (M
  I)``. So ``e_dot <= f(e)``, nondecreasing in ``e``, and the time to ``e*`` is at least ``int_0^e*
  de / f(e) = (I / (m l)) int_0^s* ds / (A + C s + B s^2)`` with ``A = F_max / M + m^2 g l^2 /
  (2 M I)``, ``B = m l / M``, ``C = m l c / (M I)`` (in closed form). It speaks of the energy
  alone, not the track: the track only lengthens the swing-up.

The bound is a time in s; a settling time is a whole number of ticks, at least the bound.
"""

from __future__ import annotations

import dataclasses
import math

from ipmj.bounds.problem import BoundSpec

__all__ = ["LowerBound", "lower_bound", "double_integrator_time", "swingup_energy_time"]


@dataclasses.dataclass(frozen=True)
class LowerBound:
    """Attributes: time, s (None where no relaxation applies); argument: which relaxation, in
    words; why_none: why there is none."""

    time: float | None
    argument: str
    why_none: str = ""


def double_integrator_time(a: float, b: float, accel: float, hold: float = math.inf) -> float:
    """Least time ``T`` for a double integrator from rest at 0, ``|x_ddot| <= accel``, to reach
    some ``x >= a`` and then stay at or below ``b >= a`` for ``hold`` s (``inf``: for ever, as
    it can by stopping; module docstring)."""
    if a <= 0:
        return 0.0
    if b < a:
        raise ValueError(f"the far edge b={b!r} must be at least a={a!r}")
    if not hold > 0:
        raise ValueError(f"hold must be a positive number of seconds (or inf), got {hold!r}")
    v_b = math.sqrt(2 * accel * (b - a))  # the fastest arrival at a that can still stop by b
    if v_b > accel * hold:  # it cannot stop within the hold: the band is checked only that long
        v_b = (b - a) / hold + accel * hold / 2
    if math.sqrt(2 * a * accel) <= v_b:
        return math.sqrt(2 * a / accel)
    return (math.sqrt(2 * v_b * v_b + 4 * a * accel) - v_b) / accel


def swingup_energy_time(params, force_limit: float, angle_band: float) -> float:
    """The least time, s, for the pendulum's energy to rise from hanging at rest to ``m g l (1
    + cos angle_band)`` under ``|F| <= force_limit`` (module docstring; ``params.cart_damping``
    must be 0). ``ValueError`` where the pivot damping is too large for the closed form."""
    p = params
    inertia = p.pendulum_inertia
    ml = p.first_moment
    a = force_limit / p.M + ml * ml * p.g / (2.0 * p.M * inertia)
    b = ml / p.M
    c = ml * p.pivot_damping / (p.M * inertia)
    top = math.sqrt(2.0 * p.gravity_moment * (1.0 + math.cos(angle_band)) / inertia)
    disc = 4.0 * a * b - c * c
    if not disc > 0:
        raise ValueError(f"pivot_damping {p.pivot_damping!r} is too large for the energy-rate bound")
    root = math.sqrt(disc)
    integral = 2.0 / root * (math.atan((2.0 * b * top + c) / root) - math.atan(c / root))
    return inertia / ml * integral


def lower_bound(spec: BoundSpec) -> LowerBound:
    """The relaxation's bound on ``spec``'s settling time (module docstring)."""
    p = spec.params
    if p.cart_damping != 0.0:
        return LowerBound(None, "", "the momentum relaxation needs cart_damping 0")
    if spec.task_def.bands is not None:
        try:
            t = swingup_energy_time(p, spec.force_limit, spec.bands[1].half_width)
        except ValueError as exc:
            return LowerBound(None, "", str(exc))
        return LowerBound(t, "energy: the pendulum's energy fed at most m l |x_ddot| |theta_dot| to reach "
                             "m g l (1 + cos band)")
    total = p.total_mass
    limit = spec.task_def.angle_limit
    r, w = spec.reference, spec.band_width
    if spec.task_def.output == "position":
        d = p.first_moment / total * (1.0 if limit >= math.pi / 2 else math.sin(limit))
        t = double_integrator_time(r - w - d, r + w + d, spec.force_limit / total, spec.hold)
        return LowerBound(t, "momentum: the centre of mass under |F| <= F_max, the cart within m l / (M + m) of it")
    if p.rod_fraction:
        return LowerBound(None, "", "the momentum-and-energy relaxation is derived for a point bob (rod_fraction 0)")
    e0 = p.gravity_moment * (1.0 - math.cos(min(limit, math.pi))) if spec.configuration == "upright" else 0.0
    v = r - w
    s = total * v - math.sqrt(p.m * total * v * v + 2.0 * p.m * e0)
    return LowerBound(max(s, 0.0) / spec.force_limit,
                      "momentum and energy: |P| <= F_max t, kinetic energy <= F_max t v_max + E0")
