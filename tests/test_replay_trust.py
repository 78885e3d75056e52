"""`ipmj replay` trusts nothing executable in a log (issue 40): a plug-in module the log names is
imported only when the command line names it too; the working folder is never searched for a
spec from a file. Replay compares every value (a NaN on one side only is a difference), the
times, internals, end, status and reason. A layout of a log whose schema is not a descriptor
set is the log's corruption error."""

from __future__ import annotations

import copy
import dataclasses
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from ipmj import log

from ipmj.gains import plugins
from ipmj.cli import main
from ipmj.loop.record import compare_runs, difference
from ipmj.log.schemas import proto_schema
from ipmj.runs.scenario import Scenario, replay, replay_controller, run_scenario

#: A module that, imported, leaves a marker file beside itself: what a crafted log would run.
EVIL = '''
from pathlib import Path
Path(__file__).with_name("IMPORTED").write_text("ran")

class Ctl:
    pass
'''

#: A plug-in of the contract (state feedback on the cart's velocity).
DAMPED = '''
class Damped:
    name = "damped"
    signal_names = ("last_force",)

    def __init__(self, *, gains):
        self.u = 0.0

    def reset(self):
        self.u = 0.0

    def __call__(self, t, state, reference):
        self.u = 10.0 * (reference - state[3])
        return self.u

    def signals(self):
        return (self.u,)
'''


@pytest.fixture(scope="module")
def run():
    """A short replayable run of a family."""
    return run_scenario(Scenario(controller="lqr", task="position", configuration="hanging", duration=0.2))


@pytest.fixture(scope="module")
def honest_log(run, tmp_path_factory) -> Path:
    return log.write(run, tmp_path_factory.mktemp("honest") / "run.mcap")


def _naming(run, controller: str):
    """``run`` with its log's scenario naming ``controller``."""
    md = copy.deepcopy(run.metadata)
    md["scenario"]["controller"] = controller
    return dataclasses.replace(run, metadata=md)


def _one_line(capsys, argv: list[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err.strip()


# --- what replay imports ----------------------------------------------------------------------

def test_a_crafted_log_naming_a_module_beside_it_never_imports_it(run, tmp_path, monkeypatch, capsys):
    (tmp_path / "evilmod.py").write_text(EVIL)
    monkeypatch.chdir(tmp_path)  # the log beside the module, replayed from their folder
    monkeypatch.syspath_prepend(str(tmp_path))  # even with the folder on the path (python -m)
    path = log.write(_naming(run, "evilmod:Ctl"), tmp_path / "evil.mcap")
    line = _one_line(capsys, ["replay", str(path)])
    assert line.startswith("ipmj replay: error: the log's controller 'evilmod:Ctl' is a plug-in module")
    assert "pass --controller 'evilmod:Ctl' if you trust it" in line
    with pytest.raises(ValueError, match="--controller 'evilmod:Ctl'"):
        replay(log.read(path))
    with pytest.raises(plugins.PluginError, match="comes from a file"):
        plugins.load("evilmod:Ctl", from_file=True)
    line = _one_line(capsys, ["replay", str(path), "--controller", "lqr"])  # a mismatch is refused first
    assert "--controller 'lqr' differs from the log's controller 'evilmod:Ctl'" in line
    assert not (tmp_path / "IMPORTED").exists() and "evilmod" not in sys.modules


def test_a_dist_info_in_the_working_folder_registers_nothing(run, tmp_path, monkeypatch, capsys):
    (tmp_path / "evilmod2.py").write_text(EVIL)
    info = tmp_path / "evil_ep-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: evil-ep\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(f"[{plugins.ENTRY_POINT_GROUP}]\nevilname = evilmod2:Ctl\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "evilname" not in plugins.registered() and "mpc" in plugins.registered()
    path = log.write(_naming(run, "evilname"), tmp_path / "evil.mcap")
    line = _one_line(capsys, ["replay", str(path)])
    assert "controller 'evilname' is neither one of" in line
    assert not (tmp_path / "IMPORTED").exists() and "evilmod2" not in sys.modules


def test_a_registered_name_is_installed_code_and_needs_no_option(run):
    assert replay_controller(_naming(run, "mpc")) == "mpc"
    assert replay_controller(run) == "lqr" and replay_controller(run, "lqr") == "lqr"


def test_a_plugin_named_on_the_command_line_replays_exactly_and_a_mismatch_is_refused(tmp_path, monkeypatch,
                                                                                        capsys):
    name = "replay_trust_damped"
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(DAMPED))
    monkeypatch.chdir(tmp_path)  # imported from the working folder, as `ipmj run --controller` does
    monkeypatch.delitem(sys.modules, name, raising=False)
    spec = f"{name}:Damped"
    assert main(["run", "--controller", spec, "--task", "velocity", "--duration", "0.2", "--out", "out"]) == 0
    (mcap,) = (tmp_path / "out").glob("*.mcap")
    capsys.readouterr()
    assert "pass --controller" in _one_line(capsys, ["replay", str(mcap)])
    assert main(["replay", str(mcap), "--controller", spec]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"controller {spec} (named by --controller")
    assert "largest difference in internals: 0\n" in out
    assert "largest difference from the logged trajectory: 0\n" in out
    line = _one_line(capsys, ["replay", str(mcap), "--controller", "othermod:Damped"])
    assert f"--controller 'othermod:Damped' differs from the log's controller '{spec}'" in line
    assert "othermod" not in sys.modules


# --- what replay compares ---------------------------------------------------------------------

def test_an_honest_log_matches_with_difference_0(honest_log, capsys):
    assert main(["replay", str(honest_log)]) == 0
    out = capsys.readouterr().out
    for name in ("time", "state", "internals", "end_time", "final_state"):
        assert f"largest difference in {name}: 0\n" in out
    assert "differs" not in out and "largest difference from the logged trajectory: 0\n" in out


@pytest.mark.parametrize("doctor, says", [
    (lambda r: r.state.__setitem__((50, 1), np.nan), "largest difference in state: inf (1 NaN on one side only)"),
    (lambda r: r.time.__iadd__(0.0005), "largest difference in time: 0.0005"),
])
def test_a_doctored_log_is_a_mismatch(run, tmp_path, doctor, says, capsys):
    doctored = dataclasses.replace(run, time=run.time.copy(), state=run.state.copy())
    doctor(doctored)
    path = log.write(doctored, tmp_path / "doctored.mcap")
    assert main(["replay", str(path)]) == 1
    out = capsys.readouterr().out
    assert says in out
    assert "largest difference from the logged trajectory: 0\n" not in out


def test_the_comparison_sees_the_end_the_final_state_the_internals_and_the_reason(run):
    assert compare_runs(run, run).equal
    c = compare_runs(run, dataclasses.replace(run, end_time=run.end_time + 1e-9, reason="made up"))
    assert c.largest["end_time"] > 0 and c.mismatches == ("reason: 'made up', logged ''",) and not c.equal
    final = run.final_state.copy()
    final[2] = np.nan
    c = compare_runs(run, dataclasses.replace(run, final_state=final))
    assert c.largest["final_state"] == np.inf and c.one_sided_nans["final_state"] == 1
    signals = dataclasses.replace(run, internals=np.zeros((len(run), 2)), internal_names=("a", "b"))
    internals = signals.internals.copy()
    internals[-1, 1] = 1e-12
    assert compare_runs(signals, dataclasses.replace(signals, internals=internals)).largest["internals"] == 1e-12
    renamed = dataclasses.replace(signals, internal_names=("a", "c"))
    assert compare_runs(signals, renamed).mismatches == ("internal signals: a, c, logged a, b",)
    short = dataclasses.replace(run, **{f: getattr(run, f)[:-1] for f in
                                        ("time", "state", "reference", "force_commanded", "force_applied",
                                         "disturbance", "internals")})
    assert compare_runs(run, short).mismatches[0].startswith("length: ")


def test_difference_is_nan_equal_only_where_both_sides_are_nan():
    d = difference(np.array([1.0, np.nan, np.nan, np.inf, 2.0]), np.array([1.0, np.nan, 0.0, np.inf, 2.5]))
    assert d.tolist() == [0.0, 0.0, np.inf, 0.0, 0.5]
    assert difference(np.zeros(3), np.zeros(4)).tolist() == [np.inf]


# --- a layout of a damaged schema -------------------------------------------------------------

@pytest.mark.parametrize("schema, why", [
    (b"not a descriptor set", "DecodeError"),
    (proto_schema("Other", ("a",)), "KeyError"),  # a descriptor set without the schema's message
])
def test_a_layout_of_a_schema_that_is_no_descriptor_set_is_the_log_s_corruption_error(run, tmp_path, monkeypatch,
                                                                                        capsys, schema, why):
    from ipmj.log import layout, writer

    name, _ = writer.log_schema()
    monkeypatch.setattr(writer, "log_schema", lambda: (name, schema))
    path = log.write(run, tmp_path / "bad_schema.mcap")
    with pytest.raises(log.LogCorruptError, match=f"the schema '{name}' of channel /log is not a protobuf"):
        layout.layout(path)
    line = _one_line(capsys, ["log", str(path), "--layout", str(tmp_path / "x.json")])
    assert line.startswith("ipmj log: error: cannot write the layout") and why in line
    assert not (tmp_path / "x.json").exists()
