"""The swing-up's floor (issue 47, item 3): ``ipmj bound --task swingup``.

References: the upper bound against its MuJoCo replay (the swing-up's own index, to the tick;
the states to 1e-6, the angle modulo whole turns); the energy-rate lower bound's closed form
against scipy's integration of its own differential inequality, and the inequality itself
against the pendulum's energy along MuJoCo runs (the optimal swing-up and an energy-pumping one).
"""

from __future__ import annotations

import functools
import importlib
import math

import numpy as np
import pytest
import scipy.integrate

from ipmj.bounds import BoundError, BoundSpec, lower_bound, simulate_forces
from ipmj.bounds import cache
from ipmj.bounds.problem import unwrap_to_start
from ipmj.bounds.relaxation import swingup_energy_time
from ipmj.bounds.replay import replay
from ipmj.cli import main
from ipmj.plant.parameters import TABLE_I
from ipmj.problem.tasks import SWINGUP

time_optimal_module = importlib.import_module("ipmj.bounds.time_optimal")


def _wrapped(d: np.ndarray) -> np.ndarray:
    d = np.array(d, dtype=float)
    d[:, 0] = np.angle(np.exp(1j * d[:, 0]))
    return d


def test_the_shipped_swingup_bound_replays_on_mujoco_at_the_same_tick_above_its_lower_bound(monkeypatch):
    monkeypatch.setattr(cache, "compute", lambda spec, **k: pytest.fail("computed"))
    spec = BoundSpec("swingup", "upright")
    entry = cache.bound(spec)
    assert entry["key"] == spec.key() and entry["key"]["task_definition"]["track_limit"] == 0.4
    forces = np.array(entry["forces"])
    assert np.max(np.abs(forces)) <= spec.force_limit + 1e-9
    check = replay(spec, forces)
    assert check.settling_time == pytest.approx(entry["settling_time"], abs=1e-12)  # the same tick
    states = simulate_forces(spec, forces)
    assert np.max(np.abs(_wrapped(check.states - states))) < 1e-6
    assert np.max(np.abs(states[:, 2])) <= SWINGUP.track_limit + 1e-9  # on the track
    assert states[0, 0] == math.pi and abs(states[-1, 0]) < spec.bands[1].half_width  # hanging to upright
    assert 0 < entry["lower"] < entry["settling_time"]


def _rate_bound(p, force_limit):
    """The right-hand side f(e) of the module docstring's inequality e_dot <= f(e)."""
    inertia, ml = p.pendulum_inertia, p.m * p.l

    def f(e):
        s = math.sqrt(max(2.0 * e / inertia, 0.0))
        return ml * s * ((force_limit + ml * s * s) / p.M + ml * (p.m * p.g * p.l / 2 + p.pivot_damping * s)
                         / (p.M * inertia))
    return f


@pytest.mark.parametrize("pivot_damping, force_limit", [(0.0, 20.0), (0.0, 5.0), (0.01, 20.0)])
def test_the_energy_bounds_closed_form_is_the_integral_of_its_inequality(pivot_damping, force_limit):
    p = TABLE_I.replace(pivot_damping=pivot_damping)
    band = SWINGUP.bands.angle
    target = p.m * p.g * p.l * (1 + math.cos(band))
    f = _rate_bound(p, force_limit)
    # t(e*) = int_0^e* de / f(e): the integrand is ~ e^-1/2 at 0, so substitute e = u^2.
    numeric, _ = scipy.integrate.quad(lambda u: 2 * u / f(u * u), 0.0, math.sqrt(target), epsabs=1e-13, epsrel=1e-12)
    assert swingup_energy_time(p, force_limit, band) == pytest.approx(numeric, rel=1e-9)


def _pendulum_energy(states, p):
    q, qd = states[:, 0], states[:, 1]
    return 0.5 * p.pendulum_inertia * qd * qd + p.m * p.g * p.l * (1 + np.cos(q))


def test_the_pendulums_energy_never_rises_faster_than_the_bound_allows_on_mujoco_runs():
    # The inequality the lower bound integrates, e_dot <= f(e), checked where it is tightest
    # (the optimal swing-up, at the limit) and on an energy-pumping run of the controller.
    from ipmj.plant.mjcf import shared_plant
    from ipmj.problem.tasks import Step
    from ipmj.loop.simulation import simulate
    from ipmj.swingup.plugin import Energy

    spec = BoundSpec("swingup", "upright")
    p = spec.params
    f = _rate_bound(p, spec.force_limit)
    optimal = replay(spec, np.array(cache.bound(spec)["forces"])).states
    plant = shared_plant("upright")
    plant.set_params(p)
    run = simulate(plant, Energy(task="swingup", configuration="upright", params=TABLE_I, control_period=0.001,
                                 gains={}, force_limit=20.0),
                   reference=Step(0.0), duration=3.0, initial_state=SWINGUP.initial_state(), angle_limit=math.inf,
                   track_limit=SWINGUP.track_limit, force_limit=20.0)
    for states in (optimal, run.state):
        e = _pendulum_energy(states, p)
        rate = np.diff(e) / 1e-3
        mid = 0.5 * (e[1:] + e[:-1])
        allowed = np.array([f(v) for v in mid])
        assert np.all(rate <= allowed * 1.001 + 1e-6)
        assert np.max(rate / np.maximum(allowed, 1e-9)) > 0.2  # the bound is not vacuous on these runs
    # So the energy's rise is no faster than the comparison solution's: the time to the top.
    e_opt = _pendulum_energy(optimal, p)
    needed = p.m * p.g * p.l * (1 + math.cos(spec.bands[1].half_width))
    first = int(np.argmax(e_opt >= needed)) * 1e-3
    assert first >= lower_bound(spec).time


def test_a_mirrored_swingup_is_carried_to_the_one_that_ends_near_zero():
    spec = BoundSpec("swingup", "upright")
    forces = np.array(cache.bound(spec)["forces"])
    states = simulate_forces(spec, forces)
    mirrored = simulate_forces(spec, -forces)  # the mirror image: it ends near 2 pi
    assert abs(mirrored[-1, 0] - 2 * math.pi) < 0.1
    x, f = unwrap_to_start(mirrored, -forces, spec.start)
    assert np.allclose(x, states, atol=1e-9) and np.array_equal(f, forces)


def test_the_track_is_part_of_the_swingups_key():
    a, b = BoundSpec("swingup", "upright"), BoundSpec("swingup", "upright", track_limit=0.3)
    assert cache.key_hash(a) != cache.key_hash(b) and b.task_def.track_limit == 0.3
    assert cache.key_hash(a) == cache.key_hash(BoundSpec("swingup", "upright", track_limit=0.4))
    with pytest.raises(ValueError, match="track_limit must be a positive number of metres"):
        BoundSpec("swingup", "upright", track_limit=-1.0)
    with pytest.raises(ValueError, match="configuration must be 'upright' for the task 'swingup'"):
        BoundSpec("swingup", "hanging")


def test_ipmj_bound_prints_the_swingups_line(capsys, tmp_path, monkeypatch):
    monkeypatch.setattr(cache, "compute", lambda spec, **k: pytest.fail("computed"))
    assert main(["bound", "--task", "swingup", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr()
    (line,) = out.out.splitlines()
    value = float(line.removeprefix("time-optimal settling time: ").removesuffix(" s"))
    assert value == pytest.approx(cache.bound(BoundSpec("swingup", "upright"))["settling_time"], abs=5e-4)
    assert "lower bound: 0.19" in out.err and "energy" in out.err and "MuJoCo replay" in out.err


def test_a_track_too_short_for_a_swingup_gets_one_line_and_status_2(capsys, tmp_path, monkeypatch):
    # Within the program's horizon (cut to 0.3 s here, for speed) no swing-up fits a 5 cm track.
    quick = functools.partial(time_optimal_module.time_optimal, max_time=0.3)
    monkeypatch.setattr(time_optimal_module, "time_optimal", quick)
    assert main(["bound", "--task", "swingup", "--track", "0.05", "--hold", "0.05", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "no swing-up within the track (+-0.05 m)" in err[-1]
    with pytest.raises(BoundError, match="no swing-up within the track"):
        quick(BoundSpec("swingup", "upright", track_limit=0.05, hold=0.05))


def test_the_swingup_in_the_hanging_configuration_gets_one_line_and_status_2(capsys):
    assert main(["bound", "--task", "swingup", "--configuration", "hanging"]) == 2
    err = capsys.readouterr().err.strip()
    assert "configuration must be 'upright' for the task 'swingup'" in err and len(err.splitlines()) == 1
