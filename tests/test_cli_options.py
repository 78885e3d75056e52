"""The option types of ``ipmj`` (``ipmj.cli.options``): every value within its stated bounds or
a one-line ``ArgumentTypeError`` that states them, the same type for the same option in every
sub-command, and ``main`` ending every bad option with status 2 and one line (issue 11)."""

from __future__ import annotations

import argparse
import contextlib
import inspect
import io
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from ipmj.cli import build_parser, main
from ipmj.cli.options import (
    BUDGET, CART_COULOMB, CART_DAMPING, CONTROL_TICK, DURATION, FORCE_LIMIT, FPS, PIVOT_DAMPING, JOBS, JSON_PATH, MAX_DURATION, MP4_PATH, PIXELS,
    RUN_BYTES_PER_SECOND, SEED, SEED_COUNT, TABLES, TUNED_GAINS, IntRange, PathWithSuffix,
)
from ipmj.cli.reproduce import add_common_options
from ipmj.experiments.tables import TABLES as TABLE_DEFS
from ipmj.gains.sets import tuned_gains
from ipmj.runs.scenario import Scenario, run_scenario
from ipmj.loop.simulation import simulate

NUMERIC = {"DURATION": DURATION, "JOBS": JOBS, "BUDGET": BUDGET, "SEED": SEED, "SEED_COUNT": SEED_COUNT,
           "FPS": FPS, "PIXELS": PIXELS, "CART_DAMPING": CART_DAMPING, "PIVOT_DAMPING": PIVOT_DAMPING,
           "CART_COULOMB": CART_COULOMB, "FORCE_LIMIT": FORCE_LIMIT}
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _texts(opt) -> st.SearchStrategy[str]:
    """Random text, and numbers in and around the bounds written every way Python reads them."""
    lo, hi = opt.minimum, opt.maximum
    near = st.one_of(st.integers(int(lo) - 3, int(lo) + 3), st.integers(int(hi) - 3, int(hi) + 3),
                     st.integers(-(10**30), 10**30))
    return st.one_of(
        st.text(max_size=30),
        near.map(str),
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.floats(min_value=lo / 2 if lo > 0 else -1.0, max_value=float(hi) * 2).map(str),
        st.sampled_from(["", " ", "1e999", "-0", "0x10", "1_000", " 7 ", "\u0661\u0662", "9" * 5000, "1\n2"]),
    )


def _bound(v: float) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


@pytest.mark.parametrize("name", sorted(NUMERIC))
def test_numeric_options_return_a_value_in_bounds_or_one_line_with_the_bounds(name):
    opt = NUMERIC[name]

    @SETTINGS
    @given(_texts(opt))
    def check(text):
        try:
            value = opt(text)
        except argparse.ArgumentTypeError as exc:
            message = str(exc)
            assert "\n" not in message and len(message) < 300
            assert f"from {_bound(opt.minimum)}" in message and f"to {_bound(opt.maximum)}" in message
            return
        if opt is FORCE_LIMIT and value == math.inf:  # none: no limit
            assert text.strip().lower() == "none"
            return
        assert opt.minimum <= value <= opt.maximum
        if isinstance(opt, IntRange):
            assert isinstance(value, int) and (not opt.even or value % 2 == 0)
        else:
            assert isinstance(value, float) and math.isfinite(value)

    check()


@SETTINGS
@given(st.one_of(st.text(max_size=30), st.lists(st.sampled_from(["IV", "x", "4", "15", "16", " ", "", "XV", "iv"]),
                                                  max_size=5).map(",".join)))
def test_table_lists_are_known_tables_or_one_line(text):
    try:
        ids = TABLES(text)
    except argparse.ArgumentTypeError as exc:
        assert "\n" not in str(exc) and "one or more of IV,V," in str(exc)
        return
    assert ids and set(ids) <= set(TABLE_DEFS) and len(set(ids)) == len(ids)


@pytest.mark.parametrize("opt", [MP4_PATH, JSON_PATH], ids=["mp4", "json"])
def test_output_paths_end_in_their_suffix_or_one_line(opt: PathWithSuffix):
    @SETTINGS
    @given(st.one_of(st.text(max_size=30), st.text(max_size=10).map(lambda t: t + opt.suffix)))
    def check(text):
        try:
            path = opt(text)
        except argparse.ArgumentTypeError as exc:
            assert "\n" not in str(exc) and f"ending in {opt.suffix}" in str(exc)
            return
        assert str(text).lower().endswith(opt.suffix) and "\x00" not in text and path.name.lower() != opt.suffix

    check()


def test_bounds_and_their_messages():
    assert DURATION("0.001") == CONTROL_TICK and DURATION("600") == MAX_DURATION
    with pytest.raises(argparse.ArgumentTypeError, match=r"^must be a number from 0\.001 s \(one control tick\) "
                       r"to 600 s \(a run keeps 152 kB per simulated second in memory, 91 MB at the maximum\), "
                       r"got '999999'$"):
        DURATION("999999")
    for opt, bad in ((DURATION, "0.0009"), (JOBS, "0"), (JOBS, "99999999999999999999"), (BUDGET, "1"),
                     (SEED, "-1"), (SEED, str(2**63)), (SEED_COUNT, "0"), (SEED_COUNT, "101"), (FPS, "0.5"),
                     (FPS, "1001"), (PIXELS, "14"), (PIXELS, "4098"), (PIXELS, "641")):
        with pytest.raises(argparse.ArgumentTypeError):
            opt(bad)
    assert FORCE_LIMIT("none") == FORCE_LIMIT(" None ") == math.inf and FORCE_LIMIT("10") == 10.0
    assert CART_DAMPING("0") == PIVOT_DAMPING("0") == CART_COULOMB("0") == 0.0
    for opt, bad in ((CART_DAMPING, "100.5"), (PIVOT_DAMPING, "-0.001"), (CART_COULOMB, "inf"), (FORCE_LIMIT, "inf"),
                     (FORCE_LIMIT, "0.001"), (FORCE_LIMIT, "nonE1"), (FORCE_LIMIT, "")):
        with pytest.raises(argparse.ArgumentTypeError):
            opt(bad)
    assert TABLES("iv, 10 ,IV") == ("IV", "X")
    for bad in (",", "", " , ", "IV,XX"):
        with pytest.raises(argparse.ArgumentTypeError, match="must name one or more of IV,V,"):
            TABLES(bad)


def test_the_control_tick_is_the_simulations():
    assert inspect.signature(simulate).parameters["control_period"].default == CONTROL_TICK


def test_a_run_keeps_the_stated_memory_per_second():
    # The hybrid records the most controller internals: the stated figure is its, within 1%.
    run = run_scenario(Scenario("hybrid", "position", "nominal", "hanging", "paper", 0, duration=1.0))
    kept = sum(v.nbytes for v in vars(run).values() if isinstance(v, np.ndarray))
    assert 0.99 * RUN_BYTES_PER_SECOND <= kept <= 1.01 * RUN_BYTES_PER_SECOND


def _options_by_command() -> dict[str, dict[str, object]]:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    table_parser = argparse.ArgumentParser()
    add_common_options(table_parser, "x")
    parsers = {**sub.choices, "table_NN.py": table_parser}
    return {name: {s: a.type for a in p._actions for s in a.option_strings if s.startswith("--")}
            for name, p in parsers.items()}


def test_one_option_one_type_in_every_sub_command():
    seen: dict[str, set[int]] = {}
    for options in _options_by_command().values():
        for flag, kind in options.items():
            seen.setdefault(flag, set()).add(id(kind))
    shared = {flag for flag, kinds in seen.items() if len(kinds) > 1}
    # --out is a folder for run and reproduce and a JSON file for tune: two meanings, two types;
    # --gains is a gain set's name for run and sweep and, as issue 22 words it, the plug-in's
    # tuned-gains file for reproduce (whose gain sets are fixed by the protocol).
    assert shared <= {"--out", "--gains"}, shared
    assert by_command_gains() == (None, None, TUNED_GAINS)
    by_command = _options_by_command()
    assert by_command["tune"]["--jobs"] is JOBS and by_command["reproduce"]["--jobs"] is JOBS
    assert by_command["table_NN.py"]["--jobs"] is JOBS and by_command["run"]["--tuned-gains"] is TUNED_GAINS


def by_command_gains():
    by_command = _options_by_command()
    return by_command["run"]["--gains"], by_command["sweep"]["--gains"], by_command["reproduce"]["--gains"]


BAD_CASES = [
    (["run"], "--duration", DURATION), (["run"], "--seed", SEED), (["tune"], "--jobs", JOBS),
    (["tune"], "--budget", BUDGET), (["tune"], "--out", JSON_PATH), (["reproduce"], "--jobs", JOBS),
    (["reproduce"], "--seeds", SEED_COUNT), (["reproduce"], "--tables", TABLES),
    (["video", "x.mcap", "-o", "x.mp4"], "--fps", FPS), (["video", "x.mcap", "-o", "x.mp4"], "--width", PIXELS),
    (["video", "x.mcap"], "--output", MP4_PATH), (["run"], "--cart-damping", CART_DAMPING),
    (["run"], "--pivot-damping", PIVOT_DAMPING), (["run"], "--cart-coulomb", CART_COULOMB),
    (["run"], "--force-limit", FORCE_LIMIT),
]


@pytest.mark.parametrize("prefix,flag,opt", BAD_CASES, ids=[f"{p[0]} {f}" for p, f, _ in BAD_CASES])
def test_main_ends_a_bad_option_with_status_2_and_one_line(prefix, flag, opt):
    @settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(st.one_of(st.text(max_size=20), st.integers(-(10**25), 10**25).map(str),
                     st.floats().map(repr)))
    def check(value):
        try:
            opt(value)
        except argparse.ArgumentTypeError:
            pass
        else:
            assume(False)  # a good value: not this test's business
        err = io.StringIO()
        with contextlib.redirect_stderr(err), pytest.raises(SystemExit) as exit_:
            main([*prefix, f"{flag}={value}"])
        assert exit_.value.code == 2
        text = err.getvalue()
        assert text.count("\n") == 1 and text.endswith("\n") and "Traceback" not in text
        assert text.startswith(f"ipmj {prefix[0]}: error: ")

    check()


def test_tuned_gains_file_option(tmp_path):
    good = tmp_path / "gains.json"
    good.write_text(json.dumps(tuned_gains()))
    assert TUNED_GAINS(str(good)) == good.absolute()
    bad_gain = tuned_gains()
    bad_gain["gains"]["pid"]["hanging"]["position"]["channels"]["position"]["kp"] = "high"
    (tmp_path / "neg.json").write_text(json.dumps(bad_gain))
    for name, text, why in (("missing", "nope.json", "No such file"), ("folder", ".", "Is a directory"),
                            ("list", "[1]", "not tuned-gains data"), ("json", "{", "Expecting"),
                            ("neg", None, "gains.pid.hanging.position")):
        path = tmp_path / f"{name}.json" if name not in ("missing", "folder") else tmp_path / text
        if text is not None and name not in ("missing", "folder"):
            path.write_text(text)
        with pytest.raises(argparse.ArgumentTypeError, match=f"must be a tuned-gains JSON file.*{why}") as exc:
            TUNED_GAINS(str(path))
        assert "\n" not in str(exc.value)
