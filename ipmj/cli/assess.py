"""``ipmj assess``: the Section III assessment of Table I's model and the paper's errata."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

__all__ = ["register", "cmd_assess"]


def _fmt_matrix(a: Sequence[Sequence[float]], indent: str = "    ") -> str:
    return "\n".join(indent + " ".join(f"{v:11.5g}" for v in row) for row in a)


def _fmt_eig(ev: Sequence[Sequence[float]]) -> str:
    return ", ".join(f"{re:.6g}{im:+.6g}j" if abs(im) > 0 else f"{re:.6g}" for re, im in ev)


def cmd_assess(args: argparse.Namespace) -> int:
    """Print (or dump as JSON) the linearisations' assessment and the computed errata."""
    import numpy as np

    from ipmj.paper.assessment import assess, errata
    from ipmj.plant.parameters import TABLE_I

    configs = ("upright", "hanging") if args.configuration == "both" else (args.configuration,)
    result = {"assessment": {c: assess(TABLE_I, c) for c in configs}, "errata": errata(TABLE_I)}
    if args.json:
        json.dump(result, sys.stdout, indent=2)
        print()
        return 0
    p = TABLE_I
    print("Table I (SI units)")
    print(f"  g = {p.g} m/s^2, m = {p.m} kg, M = {p.M} kg, l = {p.l} m, bob inertia = {p.bob_inertia:g} kg m^2")
    for c, a in result["assessment"].items():
        print(f"\nLinearisation at the {c} equilibrium, state [theta, theta_dot, x, x_dot]")
        for name in "ABCD":
            print(f"  {name} =")
            print(_fmt_matrix(a[name]))
        print(f"  controllability rank {a['controllability_rank']}, observability rank {a['observability_rank']}")
        print(f"  eigenvalues (1/s): {_fmt_eig(a['eigenvalues'])}")
        print(f"  verdict: {a['verdict']}")
    e = result["errata"]
    print("\nErrata of the paper's equations (computed)")
    lag = e["lagrangian_equilibrium"]
    print(f"  1. {lag['finding']}\n     A[1,0] of (1) = {lag['A10']:.6g} (hanging model: "
          f"{lag['A10_expected_hanging']:.6g}); eigenvalues {_fmt_eig(lag['eigenvalues'])}")
    pa = e["printed_A"]
    print(f"  2. {pa['finding']}\n     printed {pa['A10_printed']:.6g}, derived {pa['A10_derived']:.6g}, "
          f"ratio {pa['ratio_derived_over_printed']:.6g}")
    e6 = e["equation_6"]
    print(f"  3. {e6['finding']}\n     max |(6) - (1)| = {e6['max_abs_eq6_minus_eq1']:.4g}, after removing "
          f"the extra terms {e6['max_abs_difference_minus_extra_terms']:.2g}; "
          + "; ".join(e6["extra_terms"]))
    k = e["reported_K"]
    print(f"  4. {k['finding']}")
    print(f"     reported   K = {np.round(k['K_reported'], 4).tolist()}")
    print(f"     LQR printed K = {np.round(k['K_lqr_printed_A_B'], 4).tolist()}")
    print(f"     LQR hanging K = {np.round(k['K_lqr_hanging'], 4).tolist()}")
    print(f"     LQR upright K = {np.round(k['K_lqr_upright'], 4).tolist()}")
    for name, ev in k["closed_loop_eigenvalues"].items():
        print(f"     A - B K_reported, {name}: {k['closed_loop_verdicts'][name]} ({_fmt_eig(ev)})")
    ap = e["angle_pid_gain"]
    print(f"  5. {ap['finding']}\n     Kp = {ap['kp_angle']} < (M+m) g = {ap['required_minimum_(M+m)g']:.4g}")
    px = e["position_pid_alone"]
    print(f"  6. {px['finding']}")
    for c, v in px["closed_loop"].items():
        print(f"     {c}: Table II gains {v['verdict']}; stable in sweep: {v['stable_in_random_sweep']}/2000")
    return 0


def register(sub: Any) -> None:
    """Add ``ipmj assess`` to ``sub`` (what ``add_subparsers`` returned)."""
    p = sub.add_parser("assess", help="Section III assessment and the paper's errata")
    p.add_argument("--configuration", choices=("upright", "hanging", "both"), default="both")
    p.add_argument("--json", action="store_true", help="print the same as JSON")
    p.set_defaults(func=cmd_assess)
