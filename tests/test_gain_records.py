"""Gain sets as typed, frozen records (ipmj.gains.sets) and controllers built from them (ipmj.gains.build), issue 9."""

import dataclasses
import json

import numpy as np
import pytest

from ipmj.gains import sets as gainsets

from ipmj.paper import printed as paper
from ipmj.gains.build import build_controller, lqr_law
from ipmj.controllers.lqr import lqr_design, reference_gain
from ipmj.controllers.mrac import AdaptivePID
from ipmj.controllers.pid import PID
from ipmj.plant.equations import linearise
from ipmj.gains.sets import (
    FAMILIES, AdaptiveGains, FuzzyGains, GainSet, HybridGains, LQRGains, PIDGains, channels_for, paper_gain_set,
    resolve, resolve_gains, tuned_gain_sets, tuned_gains,
)
from ipmj.plant.parameters import TABLE_I
from ipmj.problem.tasks import TASKS
from ipmj.runs.scenario import Scenario
from ipmj.tuning import TUNED_FAMILIES

CONFIGS = ("upright", "hanging")
COMBOS = [(f, c, t) for f in FAMILIES for c in CONFIGS for t in TASKS]
#: The gain sets the shipped file tunes: the paper's families' (the full tune's others, ipmj's
#: MPC, and the swing-up's energy controller are a plug-in's entries, parameters by name:
#: ipmj.gains.sets.plugin_gains).
TUNED_COMBOS = [(f, c, t) for f in FAMILIES for c in CONFIGS for t in TASKS]


def test_the_data_file_round_trips_exactly():
    table = tuned_gains()["gains"]
    sets = tuned_gain_sets()
    assert set(sets) == set(TUNED_COMBOS)  # every family, configuration and task is tuned
    # and the MPC, every configuration and task; and the swing-up's energy controller, its one problem
    assert set(table) == set(TUNED_FAMILIES) | set(gainsets.SWINGUP_TUNED)
    for f in set(TUNED_FAMILIES) - set(FAMILIES):
        assert {(c, t) for c in table[f] for t in table[f][c]} == {(c, t) for c in CONFIGS for t in TASKS}
    for f in gainsets.SWINGUP_TUNED:
        assert {(c, t) for c in table[f] for t in table[f][c]} == {("upright", "swingup")}
    for (f, c, t), gain_set in sets.items():
        data = table[f][c][t]
        assert gain_set.family == f
        assert gain_set.as_dict() == data
        assert json.dumps(gain_set.as_dict()) == json.dumps(data)  # same keys, order and floats
        assert GainSet.from_dict(json.loads(json.dumps(data))) == gain_set


@pytest.mark.parametrize("family", FAMILIES)
def test_paper_gain_sets_are_typed_records_of_the_paper_numbers(family):
    for c in CONFIGS:
        for t in TASKS:
            g = paper_gain_set(family, t, c)
            assert GainSet.from_dict(g.as_dict()) == g
            if family == "lqr":
                assert g.lqr == LQRGains(K=paper.K_REPORTED) and not g.channels
                continue
            # The paper's loops, verbatim: one cart loop for VI.A, angle + position for VI.B.
            assert tuple(g.channels) == (("angle", "position") if t == "balance" else (t,))
            table = paper.PID_TABLE_III if t == "balance" else paper.PID_TABLE_II
            record = {"pid": PIDGains, "mrac": AdaptiveGains, "fuzzy": FuzzyGains, "hybrid": HybridGains}[family]
            for role, rec in g.channels.items():
                assert type(rec) is record
                parts = (rec.fuzzy, rec.adaptive) if family == "hybrid" else (rec,)
                for part in parts:
                    assert (part.kp, part.ki, part.kd) == tuple(table[role][k] for k in ("kp", "ki", "kd"))
                    if isinstance(part, AdaptiveGains):
                        assert part.gamma_p == part.gamma_feedback == gainsets.MRAC_ADAPTATION["gamma_p"] == 0.05
                    if isinstance(part, FuzzyGains):
                        assert (part.pi_scale, part.de_scale, part.output_scale) == (0.05, 0.05, 20.0)


def test_records_are_frozen_and_hashable():
    g = paper_gain_set("hybrid", "balance", "upright")
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.family = "pid"  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.channels["angle"].fuzzy.kp = 1.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        g.channels["yaw"] = g.channels["angle"]  # type: ignore[index]
    assert hash(g) == hash(GainSet.from_dict(g.as_dict()))
    # as_dict is a fresh copy: editing it changes nothing in the record.
    d = resolve_gains(Scenario("pid", "position", configuration="hanging"))
    d["channels"]["position"]["kp"] = -1.0
    assert resolve_gains(Scenario("pid", "position", configuration="hanging"))["channels"]["position"]["kp"] > 0


def test_resolution_is_parsed_once_and_matches_the_file():
    a = resolve("hybrid", "tuned", "velocity", "upright")
    assert resolve("hybrid", "tuned", "velocity", "upright") is a  # the same frozen record, not a re-parse
    assert a.as_dict() == tuned_gains()["gains"]["hybrid"]["upright"]["velocity"]
    assert resolve("pid", "paper", "balance", "hanging") is paper_gain_set("pid", "balance", "hanging")
    for f, c, t in COMBOS:
        assert resolve_gains(Scenario(f, t, configuration=c, gains="paper")) == gainsets.paper_gains(f, t, c)
        if f != "lqr":
            assert tuple(resolve(f, "tuned", t, c).channels) == channels_for(t, c)
    with pytest.raises(ValueError, match="gains must be one of paper, design, tuned; got 'optimal'"):
        resolve("pid", "optimal", "position", "upright")
    with pytest.raises(ValueError, match="^gain set 'design' exists only for lqr"):  # issue 14
        resolve("pid", "design", "position", "upright")


@pytest.mark.parametrize("data,message", [
    ({"family": "pid", "channels": {"angle": {"kp": 1.0, "ki": 0.0}}},
     r"^channels.angle is missing kd \(needs kp, ki, kd\)$"),
    ({"family": "pid", "channels": {"angle": {"kp": 1.0, "ki": 0.0, "kd": 0.0, "gamma_p": 1.0}}},
     r"^channels.angle has unknown field 'gamma_p'; allowed: kp, ki, kd$"),
    ({"family": "pid", "channels": {"angle": {"kp": float("nan"), "ki": 0.0, "kd": 0.0}}},
     r"^channels.angle: kp must be finite, got nan$"),
    ({"family": "pid", "channels": {"angle": {"kp": True, "ki": 0.0, "kd": 0.0}}},
     r"^channels.angle: kp must be a real number, got True$"),
    ({"family": "mrac", "channels": {"position": {"kp": 1, "ki": 0, "kd": 0, "gamma_p": -0.1, "gamma_i": 0,
                                                  "gamma_d": 0, "gamma_feedback": 0}}},
     r"^channels.position: gamma_p must be >= 0, got -0.1$"),
    ({"family": "fuzzy", "channels": {"position": {"kp": 1, "ki": 0, "kd": 0, "pi_scale": 0.0, "de_scale": 1,
                                                   "output_scale": 1}}},
     r"^channels.position: pi_scale must be positive, got 0.0$"),
    ({"family": "hybrid", "channels": {"angle": {"fuzzy": {}}}},
     r"^channels.angle is missing adaptive \(needs fuzzy, adaptive\)$"),
    ({"family": "pid", "channels": {"yaw": {"kp": 1.0, "ki": 0.0, "kd": 0.0}}},
     r"^unknown channel 'yaw'; allowed: angle, position, velocity$"),
    ({"family": "pid", "channels": {}}, r"^pid gain set needs channels \(role -> gains\), got \{\}$"),
    ({"family": "pid", "channels": {"angle": {"kp": 1, "ki": 0, "kd": 0}}, "K": [1, 2, 3, 4]},
     r"^pid gain set has unknown field 'K'; allowed: family, channels$"),
    ({"family": "lqr", "K": [1.0, 2.0, 3.0]}, r"^lqr gain set: K must be 4 numbers, got \[1.0, 2.0, 3.0\]$"),
    ({"family": "lqr", "K": [1.0, 2.0, 3.0, 4.0], "R": 1.0}, r"^lqr gain set: an LQR gain set has either K or"),
    ({"family": "lqr", "Q_diag": [1.0, 9.0, -230.0, 180.0], "R": 1.5},
     r"^lqr gain set: Q_diag\[2\] must be >= 0, got -230.0$"),
    ({"family": "lqr", "Q_diag": [1.0, 9.0, 230.0, 180.0], "R": 0}, r"^lqr gain set: R must be positive, got 0.0$"),
    ({"family": "lqr", "Q": [1.0]}, r"^lqr gain set has unknown field 'Q'; allowed: K, or Q_diag and R$"),
    ({"family": "mpc"}, r"^controller must be one of hybrid, lqr, pid, mrac, fuzzy; got 'mpc'$"),
    ({"channels": {}}, r"^a gain set needs a family, one of hybrid, lqr, pid, mrac, fuzzy; got"),
])
def test_bad_gain_data_raises_one_line_naming_field_value_and_what_is_allowed(data, message):
    with pytest.raises(ValueError, match=message) as info:
        GainSet.from_dict(data)
    assert "\n" not in str(info.value)


def test_records_refuse_the_wrong_record_for_the_family():
    with pytest.raises(ValueError, match="channel 'angle' of a mrac gain set must be AdaptiveGains"):
        GainSet("mrac", {"angle": PIDGains(1.0, 0.0, 0.0)})
    with pytest.raises(ValueError, match="an lqr gain set needs lqr=LQRGains"):
        GainSet("lqr", {"angle": PIDGains(1.0, 0.0, 0.0)})
    with pytest.raises(ValueError, match="fuzzy must be a FuzzyGains"):
        HybridGains(PIDGains(1.0, 0.0, 0.0), AdaptiveGains.from_pid(PIDGains(1.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match="gain set is for 'pid', not 'mrac'"):
        build_controller("mrac", paper_gain_set("pid", "position", "hanging"), task_name="position",
                         configuration="hanging")


def _outputs(controller, n=400):
    rng = np.random.default_rng(3)
    states = rng.normal(scale=[0.05, 0.2, 0.2, 0.3], size=(n, 4))
    return [controller(k * 0.001, s, 0.3) for k, s in enumerate(states)]


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("task", tuple(TASKS))
def test_a_gain_set_and_its_json_form_build_the_same_controller(family, task):
    g = resolve(family, "tuned", task, "upright")
    a = build_controller(family, g, task_name=task, configuration="upright")
    b = build_controller(family, g.as_dict(), task_name=task, configuration="upright")
    assert a.describe() == b.describe()
    assert _outputs(a) == _outputs(b)  # bit for bit


@pytest.mark.parametrize("configuration", CONFIGS)
def test_cached_lqr_law_is_the_design(configuration):
    q, r = paper.LQR_Q_DIAG, paper.LQR_R
    lin = linearise(TABLE_I, configuration)
    k = lqr_design(lin, q, r).K
    got_k, got_n = lqr_law(configuration, TABLE_I, LQRGains(Q_diag=q, R=r), "position")
    assert np.array_equal(np.asarray(got_k), k) and got_n == reference_gain(lin, k, 2)
    assert lqr_law(configuration, TABLE_I, LQRGains(Q_diag=q, R=r), "velocity") == (got_k, None)
    # A varied design model is a different key (the plant runs the variation, not the design).
    heavier = dataclasses.replace(TABLE_I, M=1.2 * TABLE_I.M)
    assert lqr_law(configuration, heavier, LQRGains(Q_diag=q, R=r), "position")[0] != got_k
    ctrl = build_controller("lqr", {"family": "lqr", "Q_diag": list(q), "R": r}, task_name="balance",
                            configuration=configuration)
    ctrl.K[0] = 1e9  # a built controller's K is its own: the cached design is untouched
    assert lqr_law(configuration, TABLE_I, LQRGains(Q_diag=q, R=r), "position")[0] == got_k


def test_adaptive_pid_steps_its_lambdas_through_pid():
    # AdaptivePID has no integral or derivative code of its own: its PID part is a PID, and
    # each sample goes through PID.update_terms with (lambda_1, lambda_2, lambda_3).
    kw = dict(kp=2.0, ki=3.0, kd=0.4, output_index=2, sample_time=0.001)
    ctrl = AdaptivePID(**kw, gamma_p=0.5, gamma_i=0.5, gamma_d=0.5, gamma_feedback=0.5)
    assert isinstance(ctrl.pid, PID) and ctrl.pid.output_limit == float("inf")
    calls = []
    original = ctrl.pid.update_terms

    def spy(p, i, d):
        calls.append((p, i, d))
        return original(p, i, d)

    ctrl.pid.update_terms = spy
    ref, y = 0.3, 0.1
    t1, t2, t3, tfb = ctrl.parameters()
    u = ctrl.step(ref, y)
    assert calls == [(t1 * ref - tfb * y, t2 * ref - tfb * y, t3 * ref - tfb * y)]
    twin = PID(**kw)
    assert u == twin.update_terms(*calls[0])
    assert (ctrl.integral, ctrl.derivative, ctrl.kp, ctrl.ki, ctrl.kd) == (twin.integral, twin.derivative, 2.0, 3.0,
                                                                            0.4)
    ctrl.reset()
    assert (ctrl.integral, ctrl.derivative, ctrl.pid.e) == (0.0, 0.0, 0.0)
