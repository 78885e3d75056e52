"""The MRAC reference model as part of a gain set (issue 14, item 2): optional fields of
``AdaptiveGains`` that default to ``MRACDefaults``, reach the controller, and run the same on
both engines."""

import numpy as np
import pytest

from ipmj.gains.build import build_controller
from ipmj.controllers.mrac import DEFAULTS
from ipmj.gains.sets import AdaptiveGains, GainSet, paper_gains
from ipmj.runs.scenario import Scenario, run_scenario

OLD = {"kp": 12.0, "ki": 0.5, "kd": 9.0, "gamma_p": 0.05, "gamma_i": 0.05, "gamma_d": 0.05, "gamma_feedback": 0.05}
MODEL = {"reference_damping": 0.6, "reference_frequency": 3.5}


def test_gains_without_a_reference_model_get_the_defaults_and_round_trip():
    old = AdaptiveGains.from_dict(OLD)
    assert (old.reference_damping, old.reference_frequency) == (DEFAULTS.damping, DEFAULTS.natural_frequency)
    new = AdaptiveGains.from_dict({**OLD, **MODEL})
    assert new.as_dict() == {**OLD, **MODEL} and AdaptiveGains.from_dict(new.as_dict()) == new
    data = {"family": "hybrid", "channels": {"position": {"fuzzy": {"kp": 1.0, "ki": 0.1, "kd": 0.5, "pi_scale": 0.05,
                                                                    "de_scale": 0.05, "output_scale": 20.0},
                                                          "adaptive": {**OLD, **MODEL}}}}
    assert GainSet.from_dict(data).as_dict() == data
    for name in MODEL:
        with pytest.raises(ValueError, match=f"^channels.position: {name} must be positive, got 0.0$"):
            GainSet.from_dict({"family": "mrac", "channels": {"position": {**OLD, name: 0.0}}})


def test_the_reference_model_reaches_the_controller():
    c = build_controller("mrac", {"family": "mrac", "channels": {"position": {**OLD, **MODEL}}},
                         task_name="position", configuration="hanging")
    (loop, _, _), = c.loops
    assert (loop.reference_model.damping, loop.reference_model.natural_frequency) == (0.6, 3.5)


def _run(family, gains, engine="native", duration=2.0):
    return run_scenario(Scenario(controller=family, task="position", configuration="hanging", duration=duration),
                        gains=gains, engine=engine)


def test_the_default_model_runs_bit_identically_and_another_changes_the_run():
    paper = paper_gains("mrac", "position", "hanging")
    explicit = {"family": "mrac", "channels": {"position": {**paper["channels"]["position"], "reference_damping":
                                                            DEFAULTS.damping, "reference_frequency":
                                                            DEFAULTS.natural_frequency}}}
    base, same = _run("mrac", paper), _run("mrac", explicit)
    assert np.array_equal(base.state, same.state) and np.array_equal(base.force_applied, same.force_applied)
    other = {"family": "mrac", "channels": {"position": {**paper["channels"]["position"], **MODEL}}}
    assert not np.array_equal(_run("mrac", other).state, base.state)


@pytest.mark.parametrize("family", ("mrac", "hybrid"))
def test_native_engine_equals_python_with_another_reference_model(family):
    adaptive = {**OLD, **MODEL, "gamma_p": 0.8, "gamma_feedback": 0.4}
    if family == "mrac":
        gains = {"family": "mrac", "channels": {"position": adaptive}}
    else:
        gains = {"family": "hybrid", "channels": {"position": {
            "fuzzy": {"kp": 12.0, "ki": 0.5, "kd": 9.0, "pi_scale": 0.05, "de_scale": 0.05, "output_scale": 20.0},
            "adaptive": adaptive}}}
    native, python = _run(family, gains, "native", 1.0), _run(family, gains, "python", 1.0)
    assert python.status == native.status == "completed"
    assert np.array_equal(native.state, python.state) and np.array_equal(native.force_applied, python.force_applied)
    names = [n for n in native.internal_names if n.endswith("model_output")]
    assert names and all(np.array_equal(native.signal(n), python.signal(n)) for n in names)
