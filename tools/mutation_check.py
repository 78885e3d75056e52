"""Hand-made mutation check of the physics, loop, metrics and controller modules.

Each mutant is one realistic one-line bug (a sign flip, an off-by-one, ``<`` for ``<=``, a
dropped term, a wrong index, a removed clamp...). For each, the script copies the repository
to a temporary folder (the real files are never edited), applies the mutant there, runs the
test files relevant to the mutated module with ``python -m pytest -x -q`` under a timeout,
and reports it as

- ``caught``: the tests failed (or timed out) on the mutant;
- ``survived``: the tests passed on the mutant, a gap in the suite;
- ``not applicable``: the original text is no longer in the file (the module was rewritten
  since the mutant was written), so the mutant says nothing about today's code;
- ``equivalent``: declared equivalent in ``MUTANTS`` (with the reason), not run.

Score = caught / (caught + survived). Usage, from the repository root::

    python tools/mutation_check.py            # every mutant
    python tools/mutation_check.py -k pid     # mutants whose file or description contain "pid"
    python tools/mutation_check.py --list     # the mutants, without running anything

Not part of the pytest suite (it runs the suite many times). Exit status 1 if any mutant
survived, 2 if the unmutated tests fail.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclasses.dataclass(frozen=True)
class Mutant:
    """One one-line bug: ``original`` (exact text, unique in ``file``) becomes ``replacement``."""

    file: str
    original: str
    replacement: str
    description: str
    equivalent: str = ""  # why the mutant cannot change behaviour; then it is not run


M = Mutant
REC = "ipmj/loop/recorder.py"
SIM, PLANT, DYN, MET, EVA = "ipmj/loop/simulation.py", "ipmj/plant/mjcf.py", "ipmj/plant/equations.py", "ipmj/indices/metrics.py", "ipmj/indices/evaluation.py"
PARAMS = "ipmj/plant/parameters.py"
SAMP = "ipmj/indices/samples.py"
XML = "models/cartpole.xml"
PID, LQR, MRAC, FUZ = ("ipmj/controllers/pid.py", "ipmj/controllers/lqr.py", "ipmj/controllers/mrac.py",
                       "ipmj/controllers/fuzzy.py")
FUZI = "ipmj/controllers/fuzzy_inference.py"
NK, NL = "ipmj/loop/native/kernel.py", "ipmj/loop/native/laws.py"

MUTANTS: list[Mutant] = [
    # --- ipmj/loop/simulation.py: the loop (written against the text before the sim.py split) ---------
    M(REC, "applied = lim if applied > lim else (-lim if applied < -lim else applied)",
      "applied = applied", "saturation removed"),
    M(REC, "applied = lim if applied > lim else (-lim if applied < -lim else applied)",
      "applied = lim if u > lim else (-lim if u < -lim else applied)",
      "saturation tests the commanded force, not commanded + disturbance"),
    M(REC, "applied = u + self._d[k]", "applied = u", "disturbance not added to the force"),
    M(SIM, "                for _ in range(steps):\n                    step(model, data)",
      "                for _ in range(steps - 1):\n                    step(model, data)",
      "a multi-step tick advances one physics step too few"),
    M(SIM, "    steps = ticks_per_step(control_period, plant.timestep)\n",
      "    steps = 1\n", "control period ignored: one physics step per tick"),
    M(SIM, "    n = round(control_period / timestep)", "    n = int(control_period / timestep)",
      "physics steps per tick truncated instead of rounded (0.6 ms / 0.2 ms = 2.999...)"),
    M(SIM, "    n = int(round(duration / control_period))", "    n = int(duration / control_period)",
      "number of ticks truncated instead of rounded"),
    M(SIM, "            state = rk4_step(state, force, timestep, params, configuration)",
      "            state = rk4_step(state, force, control_period, params, configuration)",
      "analytic plant integrates each physics step over the whole control period"),
    M(SIM, "        force = tick(theta, v[dq], q[ix], v[dx])", "        force = tick(theta, v[dx], q[ix], v[dq])",
      "velocities swapped in the measured state"),
    M(REC, "        if abs(x) > self.track_limit:", "        if x > self.track_limit:",
      "track limit only checked on the +x side"),
    M(REC, "        if abs(theta) > self.angle_limit:", "        if theta > self.angle_limit:",
      "angle limit only checked on the positive side"),
    # --- ipmj/native: the compiled callback and laws (each mutant recompiles the cached kernel) --
    M(NK, "        applied = lim if applied > lim else (-lim if applied < -lim else applied)",
      "        applied = applied", "native: saturation removed"),
    M(NK, "    if abs(theta) > cf[L.CTXF_ANGLE_LIMIT]:", "    if theta > cf[L.CTXF_ANGLE_LIMIT]:",
      "native: angle limit only checked on the positive side"),
    M(NK, "    if steps_done != k * ci[L.CTX_STEPS]:", "    if steps_done < k * ci[L.CTX_STEPS]:",
      "native: a tick due from its first step on rather than at it",
      equivalent="k grows only when tick k is evaluated, so steps_done >= k * steps first holds at "
                 "equality, at the first callback of the tick's first step: the same calls evaluate"),
    M(NK, "    if steps_done != k * ci[L.CTX_STEPS]:", "    if steps_done > k * ci[L.CTX_STEPS]:",
      "native: a tick evaluated at every callback of its steps, not once"),
    M(NK, "    applied = u + f64_ptr(ci[L.CTX_DISTURBANCE])[k]", "    applied = u",
      "native: disturbance not added to the force"),
    M(NL, "    derivative = derivative + par[p + L.PID_ALPHA] * (d_raw - derivative)",
      "    derivative = d_raw", "native PID: derivative filter dropped"),
    M(NL, "    integral = mem[m + L.AD_INTEGRAL] + l2 * dt", "    integral = mem[m + L.AD_INTEGRAL] + l3 * dt",
      "native adaptive PID: integral of lambda_3"),
    # --- ipmj/plant/equations.py --------------------------------------------------------------------
    M(DYN, "    out[..., 0] = -r0\n", "    out[..., 0] = r0\n", "sign of the cart row of the bias force"),
    M(DYN, "    r0 = force + k.first_moment * (q_dot * q_dot) * s", "    r0 = force - k.first_moment * (q_dot * q_dot) * s",
      "sign of the centrifugal term in the equations"),
    M(DYN, "    return Coefficients(params.total_mass, params.first_moment, params.pendulum_inertia,",
      "    return Coefficients(params.total_mass, params.first_moment, params.m * params.l**2,",
      "bob inertia dropped from the equations' coefficients"),
    M(DYN, "    return (h00 * r1 - h01 * r0) / det, (h11 * r0 - h01 * r1) / det",
      "    return (h00 * r1 - h01 * r0) / det, (h11 * r0 + h01 * r1) / det", "Cramer's rule: sign in x_ddot"),
    M(PARAMS, "            return self.m * self.l**2 * (1.0 - 2.0 * self.rod_fraction / 3.0) + self.bob_inertia",
      "            return self.m * self.l**2 * (1.0 - self.rod_fraction / 3.0) + self.bob_inertia",
      "rod fraction: the rod's inertia about the hinge"),
    M(PARAMS, "        return self.l * (1.0 - 0.5 * self.rod_fraction) if self.rod_fraction else self.l",
      "        return self.l * (1.0 - self.rod_fraction) if self.rod_fraction else self.l",
      "rod fraction: the pendulum's centre of mass"),
    M(DYN, "    k3 = state_derivative(state + 0.5 * dt * k2,", "    k3 = state_derivative(state + 0.5 * dt * k1,",
      "RK4 third stage built from k1"),
    M(DYN, "(k1 + 2.0 * k2 + 2.0 * k3 + k4)", "(k1 + 2.0 * k2 + k3 + k4)", "RK4 weight of k3"),
    M(DYN, "    A[3, 0] = -(ml**2) * g / det", "    A[3, 0] = (ml**2) * g / det",
      "sign of A[3, 0] in the linearisation"),
    M(DYN, "    return kinetic + k.gravity_moment * np.cos(q)",
      "    return kinetic - k.gravity_moment * np.cos(q)", "sign of the potential energy"),
    M(DYN, "    if w <= 0.0:\n        w += 2.0 * math.pi", "    if w < 0.0:\n        w += 2.0 * math.pi",
      "wrap_angle sends odd multiples of -pi to -pi instead of pi"),
    M(DYN, "        r0 = r0 - k.cart_damping * x_dot", "        r0 = r0 + k.cart_damping * x_dot",
      "plant option: sign of the cart damping in the equations"),
    M(DYN, "        r1 = r1 - k.pivot_damping * q_dot", "        r1 = r1 - k.pivot_damping * x_dot",
      "plant option: pivot damping on the cart velocity"),
    M(DYN, "        A[1, 3] = s * ml * b / det", "        A[1, 3] = ml * b / det",
      "plant option: configuration sign dropped from the cart damping's A[1, 3]"),
    M(DYN, "        A[3, 1] = s * ml * c / det", "        A[3, 1] = -s * ml * c / det",
      "plant option: sign of the pivot damping's A[3, 1]"),
    M(DYN, "    if math.isinf(limit):\n        return force", "    if True:\n        return force",
      "plant option: force limit ignored by the analytic model"),
    # --- ipmj/plant/mjcf.py -----------------------------------------------------------------------
    M(PLANT, '    model.geom_aabb[ids["rod"], 5] = ROD_RADIUS + half\n', "",
      "rod bounding box not updated by set_params",
      equivalent="mj_setConst (MuJoCo 4.0.1) recomputes geom_aabb from geom_size right after"),
    M(PLANT, '    model.site_pos[ids["bob_site"]] = (0.0, 0.0, params.l)\n', "",
      "bob site not moved by set_params"),
    M(PLANT, "        mujoco.mj_setConst(model, self.data)\n        # The statistics",
      "        # The statistics", "derived constants not recomputed after an edit (no mj_setConst)"),
    M(PLANT, '    model.body_inertia[ids["pole"]] = params.central_inertia\n', "",
      "bob inertia not edited by set_params"),
    M(PLANT, '    pole.set("diaginertia", _numbers(inertia, inertia, inertia))\n', "",
      "build_xml keeps the MJCF's bob inertia"),
    M(PLANT, "    model.geom_rbound[ids[\"rod\"]] = ROD_RADIUS + half",
      "    model.geom_rbound[ids[\"rod\"]] = half", "rod bounding radius without the capsule radius",
      equivalent="mj_setConst (MuJoCo 4.0.1) recomputes geom_rbound from geom_size right after"),
    M(PLANT, "                d.qvel[self.dof_theta],\n", "                d.qvel[self.dof_x],\n",
      "state read-out: cart velocity in place of the pendulum rate"),
    M(PLANT, "        _update_statistics(model, self._scratch, cache=self._statistics, key=params)\n", "",
      "model statistics (meanmass, meaninertia, meansize) left stale by set_params"),
    M(PLANT, "    model.dof_frictionloss[ids[\"dof_x\"]] = params.cart_coulomb\n", "",
      "plant option: dry friction not edited by set_params"),
    M(PLANT, "    model.dof_damping[ids[\"dof_theta\"]] = params.pivot_damping\n", "",
      "plant option: pivot damping not edited by set_params"),
    M(PLANT, "    model.actuator_ctrllimited[act] = limited\n", "",
      "plant option: force limit not switched on or off by set_params"),
    M(PLANT, '    _set(slide, "frictionloss", _number(params.cart_coulomb) if params.cart_coulomb else None)\n', "",
      "plant option: build_xml drops the dry friction"),
    M(PLANT, "            cart_coulomb=float(m.dof_frictionloss[self.dof_x]),",
      "            cart_coulomb=float(m.dof_frictionloss[self.dof_theta]),",
      "plant option: dry friction read back from the hinge"),
    # --- models/cartpole.xml: the shipped values (build_xml rewrites most of them) -------------
    M(XML, '<inertial pos="0 0 0" mass="1.2"', '<inertial pos="0 0 0" mass="1.25"', "cart mass off Table I"),
    M(XML, '<inertial pos="0 0 0.36" mass="0.2"', '<inertial pos="0 0 0.35" mass="0.2"', "bob position off Table I"),
    M(XML, 'integrator="RK4"', 'integrator="Euler"', "MJCF integrator not RK4"),
    M(XML, '<joint damping="0" armature="0"', '<joint damping="0.01" armature="0"', "default joint damping"),
    # --- ipmj/indices/metrics.py ---------------------------------------------------------------------
    M(MET, "    return 100.0 * excess / abs(step) if excess > 0 else 0.0",
      "    return 100.0 * excess / abs(yf) if excess > 0 else 0.0",
      "overshoot relative to the final value, not to the step size"),
    M(MET, "    excess = float(np.max(math.copysign(1.0, step) * (ya - yf)))",
      "    excess = float(np.max(ya - yf))", "overshoot ignores the direction of the step"),
    M(MET, "    k = _settle_index(np.abs(ya - yf) >= b * abs(step))", "    k = _settle_index(np.abs(ya - yf) > b * abs(step))",
      "a sample exactly on the band edge counts as inside"),
    M(SAMP, "    return 0 if idx.size == 0 else int(idx[-1]) + 1", "    return 0 if idx.size == 0 else int(idx[-1])",
      "settling index off by one (the last outside sample)"),
    M(MET, "    swing = float(np.max(-math.copysign(1.0, yp) * ya[p:]))",
      "    swing = float(np.max(-math.copysign(1.0, yp) * ya))",
      "regulation overshoot counts swings before the largest excursion"),
    M(MET, "    return float(ta[k0 + int(np.argmax(np.abs(ya[k0:])))] - t0)",
      "    return float(ta[int(np.argmax(np.abs(ya[k0:])))] - t0)", "peak time indexes from the record start"),
    M(MET, "    return float(np.mean(r[sel] - ya[sel]))", "    return float(np.mean(ya[sel] - r[sel]))",
      "sign of the steady-state error"),
    # --- ipmj/indices/evaluation.py ------------------------------------------------------------------
    M(EVA, "        idx[\"settling_time\"] = math.inf  # still moving in the final window: not settled",
      "        pass", "a response still moving in the final window counts as settled"),
    M(EVA, "    settled_at = idx[\"settling_time\"] + (task.reference.start if kind == \"step\" else t[0])",
      "    settled_at = idx[\"settling_time\"]", "final-window rule forgets the step's start time"),
    M(EVA, "    final = float(y[t >= window_start].mean())", "    final = float(y[-1])",
      "final value is the last sample, not the final-window mean"),
    M(EVA, "    if math.isfinite(settled_at) and settled_at > window_start:",
      "    if math.isfinite(settled_at) and settled_at > t[-1]:", "final-window rule checks the record's end"),
    # --- ipmj/controllers/pid.py -------------------------------------------------------------
    M(PID, "            if integrand * self.ki * (1.0 if u > 0 else -1.0) <= 0:",
      "            if integrand * self.ki * (1.0 if u > 0 else -1.0) >= 0:", "anti-windup clamp inverted"),
    M(PID, "                self.integral = integral  # integrating back out of saturation is allowed",
      "                pass", "integrator frozen even when it would unwind the saturation"),
    M(PID, "        if u > lim or u < -lim:", "        if u > lim:", "negative saturation of the PID output forgotten"),
    M(PID, "            u += sign * loop.step(reference if tracks else 0.0, state[loop.output_index])",
      "            u += sign * loop.step(0.0 if tracks else reference, state[loop.output_index])",
      "LoopSum gives the reference to the wrong loops"),
    M(PID, "        self.derivative += self._alpha * (d_raw - self.derivative)",
      "        self.derivative = self._alpha * d_raw", "derivative filter loses its memory"),
    # --- ipmj/controllers/lqr.py -------------------------------------------------------------
    M(LQR, "        self._x_ref += reference * self.dt\n        return u",
      "        self._x_ref += reference * self.dt * 2\n        return u",
      "velocity task integrates the reference twice as fast"),
    M(LQR, "    dc = float(-(c @ np.linalg.solve(acl, lin.B))[0, 0])", "    dc = float((c @ np.linalg.solve(acl, lin.B))[0, 0])",
      "sign of equation (11)'s DC gain"),
    # --- ipmj/controllers/mrac.py ------------------------------------------------------------
    M(MRAC, "            norm = alpha + ym * ym + phi * phi", "            norm = alpha + ym * ym",
      "normalisation drops the feedback regressor"),
    M(MRAC, "            t2 = min(lim, max(-lim, t2 - dt * self.gamma_i * g_ff))",
      "            t2 = max(-lim, t2 - dt * self.gamma_i * g_ff)", "theta_2 not clamped from above"),
    M(MRAC, "        l2 = t2 * r - fb", "        l2 = t1 * r - fb", "integral term uses theta_1"),
    M(MRAC, "            t3 = min(lim, max(-lim, t3 - dt * self.gamma_d * g_ff))",
      "            t3 = min(lim, max(-lim, t3 + dt * self.gamma_d * g_ff))", "sign of theta_3's MIT rule"),
    # --- ipmj/controllers/fuzzy.py -----------------------------------------------------------
    M(FUZ, "        de = 0.0 if prev is None else (e - prev) / T", "        de = 0.0 if prev is None else (prev - e) / T",
      "sign of the change of error"),
    M(FUZI, "                w = mi if mi < mj else mj", "                w = mi if mi > mj else mj",
      "rule strength is max, not min"),
    M(FUZI, "        if x < hi:\n            w = p.ov_w[j]", "        if x <= hi:\n            w = p.ov_w[j]",
      "fuzzification boundary",
      equivalent="at x == hi the mutant adds the left term with degree exactly 0, which fires no rule "
                 "(min with 0 is 0, never above a cut) and changes no sum"),
]

#: Test files per mutated module (missing files, e.g. after a move, are skipped).
TESTS = {
    REC: ["tests/test_sim.py", "tests/test_saturation.py", "tests/test_control_period.py",
          "tests/test_limits_and_angles.py", "tests/test_sim_inputs.py"],
    SIM: ["tests/test_sim.py", "tests/test_saturation.py", "tests/test_control_period.py",
          "tests/test_limits_and_angles.py"],
    DYN: ["tests/test_physics.py", "tests/test_sim.py", "tests/test_limits_and_angles.py",
          "tests/test_plant_options.py", "tests/test_equations_once.py"],
    PARAMS: ["tests/test_equations_once.py", "tests/test_rod_fraction.py"],
    PLANT: ["tests/test_plant.py", "tests/test_plant_constants.py", "tests/test_mjcf_values.py",
            "tests/test_physics.py", "tests/test_sim.py", "tests/test_plant_options.py"],
    XML: ["tests/test_mjcf_values.py", "tests/test_plant.py"],
    MET: ["tests/test_metrics.py", "tests/test_step_indices_offset.py"],
    SAMP: ["tests/test_metrics.py", "tests/test_step_indices_offset.py"],
    EVA: ["tests/test_settling_window.py", "tests/test_gain_sets.py"],
    PID: ["tests/test_controllers.py", "tests/test_mrac.py", "tests/test_controller_edges.py"],
    LQR: ["tests/test_controllers.py", "tests/test_controller_edges.py"],
    MRAC: ["tests/test_mrac.py", "tests/test_controller_edges.py"],
    FUZ: ["tests/test_fuzzy.py", "tests/test_controller_edges.py"],
    NK: ["tests/test_native.py", "tests/test_limits_and_angles.py", "tests/test_saturation.py"],
    NL: ["tests/test_native.py"],
    FUZI: ["tests/test_fuzzy.py", "tests/test_controller_edges.py"],
}


def copy_repository(dest: Path) -> None:
    ignore = shutil.ignore_patterns(".git", ".venv", "__pycache__", ".pytest_cache", "out", "*.mcap", "*.mp4",
                                    "reproduction", "*.egg-info", "build", "dist")
    shutil.copytree(ROOT, dest, ignore=ignore, dirs_exist_ok=True)


def run_tests(repo: Path, files: list[str], timeout: float) -> tuple[str, float, str]:
    """``("passed" | "failed" | "timeout", seconds, last output line)``."""
    env = {**os.environ, "PYTHONPATH": str(repo), "PYTHONDONTWRITEBYTECODE": "1"}
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *files]
    start = time.monotonic()
    try:
        proc = subprocess.run(cmd, cwd=repo, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout", time.monotonic() - start, ""
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    return ("passed" if proc.returncode == 0 else "failed"), time.monotonic() - start, (lines[-1] if lines else "")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-k", default="", help="only mutants whose file or description contain this text")
    ap.add_argument("--timeout", type=float, default=600.0, help="per mutant, s (default 600)")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    args = ap.parse_args(argv)
    chosen = [m for m in MUTANTS if args.k.lower() in (m.file + " " + m.description).lower()]
    if args.list:
        for i, m in enumerate(chosen, 1):
            print(f"{i:2d} {m.file}: {m.description}{'  [equivalent]' if m.equivalent else ''}")
        return 0

    results: dict[str, list[Mutant]] = {"caught": [], "survived": [], "not applicable": [], "equivalent": []}
    with tempfile.TemporaryDirectory(prefix="ipmj-mut-") as tmp:
        repo = Path(tmp) / "repo"
        copy_repository(repo)
        files_needed = sorted({f for m in chosen for f in TESTS[m.file] if (repo / f).is_file()})
        status, secs, last = run_tests(repo, files_needed, args.timeout)
        print(f"unmutated: {status} in {secs:.0f} s ({last})", flush=True)
        if status != "passed":
            return 2
        for i, m in enumerate(chosen, 1):
            label = f"[{i:2d}/{len(chosen)}] {m.file}: {m.description}"
            if m.equivalent:
                results["equivalent"].append(m)
                print(f"{label}: equivalent ({m.equivalent})", flush=True)
                continue
            path = repo / m.file
            text = path.read_text()
            count = text.count(m.original)
            if count == 0:
                results["not applicable"].append(m)
                print(f"{label}: not applicable (original text not found)", flush=True)
                continue
            if count > 1:
                raise SystemExit(f"{label}: original text occurs {count} times; make it unique")
            files = [f for f in TESTS[m.file] if (repo / f).is_file()]
            path.write_text(text.replace(m.original, m.replacement))
            try:
                status, secs, last = run_tests(repo, files, args.timeout)
            finally:
                path.write_text(text)
            verdict = "survived" if status == "passed" else "caught"
            results[verdict].append(m)
            how = "timed out" if status == "timeout" else last
            print(f"{label}: {verdict.upper() if verdict == 'survived' else verdict} in {secs:.0f} s ({how})",
                  flush=True)

    caught, survived = len(results["caught"]), len(results["survived"])
    total = caught + survived
    print()
    print(f"caught {caught} / {total} ({100.0 * caught / total if total else 100.0:.0f} %); "
          f"{len(results['equivalent'])} declared equivalent, {len(results['not applicable'])} not applicable")
    for m in results["survived"]:
        print(f"  survived: {m.file}: {m.description}")
    for m in results["not applicable"]:
        print(f"  not applicable: {m.file}: {m.description}")
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
