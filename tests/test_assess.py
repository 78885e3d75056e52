"""Section III assessment and computed errata, through the library and the CLI."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from ipmj.paper.assessment import assess, errata
from ipmj.cli import main
from ipmj.plant.parameters import TABLE_I


def test_ranks_eigenvalues_and_verdicts():
    up, down = assess(TABLE_I, "upright"), assess(TABLE_I, "hanging")
    for a in (up, down):
        assert a["controllability_rank"] == 4 and a["observability_rank"] == 4
    re_up = [e[0] for e in up["eigenvalues"]]
    assert max(re_up) == pytest.approx(5.64, abs=0.005)
    assert max(re_up) == pytest.approx(math.sqrt((1.4 * 9.8) / (1.2 * 0.36)), rel=1e-6)
    assert up["verdict"] == "unstable"
    assert down["verdict"] == "not asymptotically stable"
    assert max(abs(e[0]) for e in down["eigenvalues"]) < 1e-9


def test_errata_are_computed():
    e = errata(TABLE_I)
    assert e["lagrangian_equilibrium"]["verdict"] == "not asymptotically stable"
    assert e["lagrangian_equilibrium"]["max_abs_difference_from_hanging_model"] < 1e-6
    assert e["printed_A"]["ratio_derived_over_printed"] == pytest.approx(9.8, rel=1e-12)
    assert e["printed_A"]["other_entries_max_abs_difference"] < 1e-6
    assert e["equation_6"]["max_abs_eq6_minus_eq1"] > 1.0
    assert e["equation_6"]["max_abs_difference_minus_extra_terms"] < 1e-12
    assert e["equation_6"]["max_abs_difference_at_zero_cart_velocity"] == 0.0
    k = e["reported_K"]
    assert k["matching_entries"]["printed"] == [2]
    assert k["sqrt_Q33_over_R"] == pytest.approx(12.3828, abs=1e-4)
    assert k["closed_loop_verdicts"] == {
        "hanging": "asymptotically stable",
        "upright": "unstable",
        "upright_theta_flipped": "unstable",
        "printed": "unstable",
    }
    assert e["angle_pid_gain"]["sufficient"] is False
    pid = e["position_pid_alone"]["closed_loop"]
    assert pid["upright"]["stable_in_random_sweep"] == 0
    assert pid["hanging"]["stable_in_random_sweep"] > 0


def test_cli_assess_text_and_json(capsys):
    assert main(["assess"]) == 0
    text = capsys.readouterr().out
    assert "controllability rank 4, observability rank 4" in text
    assert "A - B K_reported, hanging: asymptotically stable" in text
    assert main(["assess", "--json", "--configuration", "upright"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert list(data["assessment"]) == ["upright"]
    assert np.allclose(data["assessment"]["upright"]["B"], [[0], [-1 / (1.2 * 0.36)], [0], [1 / 1.2]], rtol=1e-6)


def test_cli_bad_option_exits_nonzero():
    proc = subprocess.run(
        [sys.executable, "-m", "ipmj.cli", "assess", "--configuration", "sideways"],
        capture_output=True, text=True,
    )
    assert proc.returncode == 2
    assert "invalid choice: 'sideways'" in proc.stderr
