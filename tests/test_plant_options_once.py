"""A plant's options described once (issue 41, item 3): ``ipmj.plant.parameters.PLANT_OPTIONS``.

The command line's flags, the sweep axes, the environments' options, a scenario's fields, stem
and key, and the checks all come from that one table: a test here adds an option to the table
(and its field) in a subprocess and sees it reach each of them. A field added at its default
leaves every key as it was.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import pytest

from ipmj.envs.core import EnvOptions
from ipmj.plant.parameters import LATER_FIELDS, PLANT_OPTIONS, TABLE_I, CartPoleParams
from ipmj.runs.scenario import Scenario
from ipmj.sweep.grid import AXES


def test_every_option_is_a_field_of_the_parameters_the_scenario_and_the_environment():
    params = {f.name for f in dataclasses.fields(CartPoleParams)}
    scenario = {f.name for f in dataclasses.fields(Scenario)}
    env = {f.name for f in dataclasses.fields(EnvOptions)}
    for o in PLANT_OPTIONS:
        assert o.name in params and o.name in scenario and o.name in env and o.name in AXES, o.name
        assert AXES[o.name].maximum == o.high and AXES[o.name].unit == o.unit


def test_every_option_is_a_flag_of_run_and_bound_with_its_range():
    from ipmj.cli.command import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for command in ("run", "bound"):
        flags = {s: a for a in sub.choices[command]._actions for s in a.option_strings}
        for o in PLANT_OPTIONS:
            action = flags[o.flag]
            assert action.default == o.default and f"{o.high:g}" in action.help, (command, o.flag)
            with pytest.raises(Exception):
                action.type(str(o.high * 2 + 1))


def test_the_shipped_keys_hold_at_the_defaults_of_a_later_option():
    # The bounds' and the scenarios' keys, and the parameters' records, hold no later field at
    # its default: the shipped bounds still load (tests/test_bounds.py looks them up).
    from ipmj.bounds import BoundSpec

    spec = BoundSpec("position", "upright", force_limit=20.0)
    assert set(LATER_FIELDS) and not set(LATER_FIELDS) & set(spec.key()["plant"])
    assert not set(LATER_FIELDS) & set(Scenario("lqr", "position").as_dict())
    assert not set(LATER_FIELDS) & set(TABLE_I.as_dict())
    rod = BoundSpec("position", "upright", force_limit=20.0, params=TABLE_I.replace(rod_fraction=0.5))
    assert rod.key()["plant"]["rod_fraction"] == 0.5 and rod.key() != spec.key()


NEW_OPTION = '''
import argparse, dataclasses
import ipmj.plant.parameters as p

# A new option: its entry in the table, before anything that derives from it is imported.
p.PLANT_OPTIONS = p.PLANT_OPTIONS + (p.PlantOption("cart_armature", "kg", 5.0, "rotor inertia seen by the cart",
                                                   "four times the cart", "ca", "A"),)
from ipmj.cli.options import add_plant_options, plant_options_of
from ipmj.envs.core import EnvOptions
from ipmj.runs.scenario import PLANT_OPTIONS, Scenario
from ipmj.sweep.grid import AXES

ap = argparse.ArgumentParser()
add_plant_options(ap)
print(plant_options_of(ap.parse_args(["--cart-armature", "0.5"]))["cart_armature"])
print("cart_armature" in {f.name for f in dataclasses.fields(Scenario)},
      "cart_armature" in {f.name for f in dataclasses.fields(EnvOptions)},
      AXES["cart_armature"].maximum, PLANT_OPTIONS["cart_armature"])
'''


def test_a_new_option_reaches_every_form_from_its_entry_alone():
    # The flag, its type and value, the scenario's and the environment's fields, the sweep axis
    # and the scenario's defaults, from the entry (its CartPoleParams field is the one other line).
    out = subprocess.run([sys.executable, "-c", NEW_OPTION], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["0.5", "True", "True", "5.0", "0.0"]


def test_a_scenario_with_a_rod_names_it_in_its_stem_and_key_and_refuses_a_bad_one():
    s = Scenario("lqr", "position", rod_fraction=0.5)
    assert s.stem.endswith("_rf0.5") and ("rod_fraction", 0.5) in s.key
    assert Scenario.from_dict(json.loads(json.dumps(s.as_dict()))) == s
    with pytest.raises(ValueError, match="rod_fraction must be between 0 and 1"):
        Scenario("lqr", "position", rod_fraction=1.5)
    with pytest.raises(ValueError, match="rod_fraction"):
        EnvOptions(rod_fraction=-0.5)
