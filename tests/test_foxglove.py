"""Logs that open as a scene in Foxglove: ``/scene`` (``foxglove.SceneUpdate``) and ``/log``
(``foxglove.Log``) in every run log, a layout whose every path resolves, and live viewing over
Foxglove's WebSocket protocol.

Every message is decoded with ``foxglove_schemas_protobuf`` (Foxglove's published classes,
not ipmj's writer) and read with the ``mcap`` library. Geometry is checked against the closed
form of models/cartpole.xml: cart at ``(x, 0, 0)``, bob at ``(x + l sin q, 0, l cos q)`` with
``q = theta`` upright and ``theta + pi`` hanging, to 1e-9 m (MuJoCo's kinematics give it to
rounding). Sizes are a promise for one machine and for any: the encoding is exact, the
compressed size depends only on the bytes.
"""

from __future__ import annotations

import json
import math
import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import make_reader

from ipmj import log
from ipmj.log.layout import layout, message_paths
from ipmj.log.scene import DEFAULT_SCENE_RATE, frame_ticks
from ipmj.plant.parameters import TABLE_I
from ipmj.runs.scenario import Scenario, run_scenario

ROOT = Path(__file__).resolve().parents[1]
TOL = 1e-9  # m


def _messages(path: Path, topic: str) -> list:
    with open(path, "rb") as f:
        return [m for _, _, m in make_reader(f).iter_messages(topics=[topic], log_time_order=True)]


def _decoded(path: Path, topic: str, cls) -> list[tuple[int, object]]:
    out = []
    for m in _messages(path, topic):
        msg = cls()
        msg.ParseFromString(m.data)
        out.append((m.log_time, msg))
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, tuple[object, Path]]:
    """Logged runs: upright (a varied mass and length), hanging (velocity task), and one that falls."""
    out = tmp_path_factory.mktemp("foxglove")
    # No force limit: the runs (and the fall) these tests were written on.
    cases = {
        "upright_varied": Scenario(controller="lqr", condition="mass_length_variation", configuration="upright",
                                   task="position", duration=2.0, force_limit=math.inf),
        "hanging_velocity": Scenario(controller="pid", configuration="hanging", task="velocity", duration=2.0,
                                     force_limit=math.inf),
        "fell": Scenario(controller="hybrid", gains="paper", configuration="upright", task="position",
                         force_limit=math.inf),
    }
    done = {}
    for name, sc in cases.items():
        run = run_scenario(sc)
        done[name] = (run, log.write(run, out / f"{name}.mcap"))
    return done


@pytest.mark.parametrize("name", ["upright_varied", "hanging_velocity", "fell"])
def test_every_scene_places_the_cart_and_the_bob_at_the_logged_state(runs, name):
    run, path = runs[name]
    scenes = _decoded(path, "/scene", SceneUpdate)
    l = run.metadata["params"]["l"]
    offset = math.pi if run.metadata["configuration"] == "hanging" else 0.0
    times = np.round(run.time * 1e9).astype(np.int64)
    assert scenes, "no /scene message"
    for log_time, scene in scenes:
        k = int(np.searchsorted(times, log_time))
        assert times[k] == log_time  # at a logged time, that tick's state
        theta, _, x, _ = run.state[k]
        (entity,) = scene.entities
        assert entity.frame_id == "world" and entity.id == "cartpole"
        assert entity.timestamp.seconds * 10**9 + entity.timestamp.nanos == log_time
        rail, cart = entity.cubes[:2]  # then the reference marker, for a position task
        (rod,), (bob,) = entity.cylinders, entity.spheres
        q = theta + offset
        c, b = cart.pose.position, bob.pose.position
        assert abs(c.x - x) <= TOL and abs(c.y) <= TOL and abs(c.z) <= TOL
        assert abs(b.x - (x + l * math.sin(q))) <= TOL and abs(b.y) <= TOL and abs(b.z - l * math.cos(q)) <= TOL
        r = rod.pose.position  # the rod between the hinge and the bob, along it, of length l
        assert abs(r.x - (x + l / 2 * math.sin(q))) <= TOL and abs(r.z - l / 2 * math.cos(q)) <= TOL
        assert abs(rod.size.z - l) <= TOL
        o = rod.pose.orientation  # a turn of q about +y
        assert abs(abs(o.w) - abs(math.cos(q / 2))) <= TOL and abs(abs(o.y) - abs(math.sin(q / 2))) <= TOL
        assert cart.size.x == pytest.approx(0.16) and rail.size.x == pytest.approx(4.0)  # the MJCF's boxes


def test_a_varied_length_is_drawn_at_its_length(runs):
    run, path = runs["upright_varied"]
    l = run.metadata["params"]["l"]
    assert abs(l - TABLE_I.l) > 0.01
    _, scene = _decoded(path, "/scene", SceneUpdate)[0]
    assert abs(scene.entities[0].cylinders[0].size.z - l) <= TOL


def test_scenes_come_at_the_scene_rate_and_the_reference_is_drawn(runs):
    run, path = runs["upright_varied"]
    scenes = _decoded(path, "/scene", SceneUpdate)
    assert len(scenes) == round(run.time[-1] * DEFAULT_SCENE_RATE) + 1 - (run.time[-1] * DEFAULT_SCENE_RATE % 1 > 0)
    gaps = np.diff([t for t, _ in scenes])
    assert np.all(gaps == round(1e9 / DEFAULT_SCENE_RATE))
    k = int(np.searchsorted(np.round(run.time * 1e9), scenes[-1][0]))
    assert scenes[-1][1].entities[0].cubes[2].pose.position.x == pytest.approx(run.reference[k])  # marker on the rail
    vrun, vpath = runs["hanging_velocity"]
    _, vscene = _decoded(vpath, "/scene", SceneUpdate)[-1]
    (arrow,) = vscene.entities[0].arrows  # a velocity reference: an arrow of 1 s times it
    assert arrow.shaft_length == pytest.approx(abs(vrun.reference[-1]))


def test_frame_ticks_pick_the_first_tick_at_or_after_each_frame_time():
    t = np.arange(0, 100) * 0.007  # a 7 ms control period against 20 ms frames
    picks, last = frame_ticks(t, 50.0, -1)
    assert len(picks) == 35 and last == 34  # frames at 0, 20, ..., 680 ms: the ticks reach 693 ms
    for j, p in enumerate(picks):
        assert t[p] >= j * 0.02 - 1e-12 and (p == 0 or t[p - 1] < j * 0.02 - 1e-12)
    again, _ = frame_ticks(t[50:], 50.0, int(t[49] * 50 + 1e-9))  # continued across chunks
    assert list(again + 50) == [p for p in picks if p >= 50]


@pytest.mark.parametrize("name,level,words", [("upright_varied", "INFO", "run completed at t = 2 s"),
                                              ("fell", "WARNING", "run fell at t = 0.342 s: pendulum angle")])
def test_the_log_channel_holds_the_start_and_the_end(runs, name, level, words):
    run, path = runs[name]
    lines = _decoded(path, "/log", Log)
    (t0, start), (t1, end) = lines
    assert t0 == 0 and start.level == Log.INFO and start.message.startswith("run started: ")
    assert start.name == "ipmj" and run.metadata["scenario"]["controller"] in start.message
    assert t1 == round(run.end_time * 1e9) and end.level == Log.Level.Value(level)
    assert end.message.startswith(words) and run.reason in end.message
    assert end.timestamp.seconds * 10**9 + end.timestamp.nanos == t1


def test_the_scene_keeps_a_log_within_ten_percent_of_its_size(tmp_path):
    run = run_scenario(Scenario(controller="hybrid", configuration="hanging", task="position", duration=10.0))
    with_scene = log.write(run, tmp_path / "with.mcap").stat().st_size
    without = log.write(run, tmp_path / "without.mcap", scene_rate=0).stat().st_size
    assert "/scene" not in {c.topic for c in log.info(tmp_path / "without.mcap").channels}
    assert with_scene / without <= 1.10, with_scene / without
    back = log.read(tmp_path / "with.mcap")
    assert back.equals(log.read(tmp_path / "without.mcap")) and back.equals(run)  # bit for bit


@pytest.mark.parametrize("rate", [-1.0, math.nan, math.inf, "50", True])
def test_a_bad_scene_rate_is_refused_before_the_file_exists(tmp_path, rate):
    run = run_scenario(Scenario(controller="lqr", task="position", duration=0.1))
    with pytest.raises(ValueError, match="scene_rate must be"):
        log.write(run, tmp_path / "x.mcap", scene_rate=rate)
    assert not list(tmp_path.iterdir())


def test_a_crafted_model_is_not_compiled_by_the_writer(tmp_path):
    # A run whose model.xml reaches outside itself is drawn on models/cartpole.xml with its
    # parameters: the writer never compiles what the guard refuses (read then refuses the log).
    run = run_scenario(Scenario(controller="lqr", task="position", duration=0.1))
    run.model_xml_source = '<mujoco><include file="/etc/passwd"/></mujoco>'
    path = log.write(run, tmp_path / "x.mcap")
    with open(path, "rb") as f:
        (scene,) = [c for c in make_reader(f).get_summary().channels.values() if c.topic == "/scene"]
    assert scene.metadata["geometry"].startswith("models/cartpole.xml with the run's parameters (model.xml refused")
    assert len(_messages(path, "/scene")) == 5  # 0, 20, ..., 80 ms


# -- layouts --

FAMILIES = ["hybrid", "lqr", "pid", "mrac", "fuzzy", "examples.sliding_mode:SlidingMode"]


@pytest.mark.parametrize("controller", FAMILIES)
def test_every_path_of_a_layout_resolves_in_its_log(tmp_path, controller, unresolved_paths, monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT))  # examples/ is a folder of the repository
    for configuration, task in (("upright", "position"), ("hanging", "velocity")):
        sc = Scenario(controller=controller, configuration=configuration, task=task, duration=0.5,
                      **({"sensor_noise": (1e-3, 0, 0, 0)} if controller == "lqr" else {}))
        path = log.write(run_scenario(sc), tmp_path / f"{configuration}.mcap")
        lay = layout(path)
        paths = message_paths(lay)
        assert unresolved_paths(lay, path) == []
        assert {"/scene", "/log", "/state.theta", "/control.reference", "/control.force_commanded",
                "/control.force_applied"} <= set(paths)
        assert ("/state.x_dot" if task == "velocity" else "/state.x") in paths
        internals = {c.topic for c in log.info(path).channels} & {"/controller/internals"}
        assert any(p.startswith("/controller/internals.") for p in paths) == bool(internals)
        if controller == "lqr":
            assert "/measured_state.theta" in paths
        panels = {k.split("!")[0] for k in lay["configById"]}
        assert panels == {"3D", "Plot", "RosOut"}


def test_ipmj_log_writes_the_layout(tmp_path, unresolved_paths):
    from ipmj.cli import main

    path = log.write(run_scenario(Scenario(controller="hybrid", task="position", duration=0.5)), tmp_path / "h.mcap")
    out = tmp_path / "h.layout.json"
    assert main(["log", str(path), "--layout", str(out)]) == 0
    lay = json.loads(out.read_text())
    assert unresolved_paths(lay, path) == [] and len(lay["configById"]) == 6  # 3D, log, 4 plots
    ids = set(re.findall(r'"((?:3D|Plot|RosOut)![a-z0-9]+)"', json.dumps(lay["layout"])))
    assert ids == set(lay["configById"])  # every panel is placed, none twice


# -- live --

def _ipmj(*args: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("IPMJ_TUNED_GAINS", None)
    return subprocess.Popen([sys.executable, "-m", "ipmj.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def _url(p: subprocess.Popen) -> str:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        line = p.stderr.readline()
        if not line:
            break
        m = re.search(r"live: (ws://127\.0\.0\.1:\d+):", line)
        if m:
            return m.group(1)
    p.kill()
    raise AssertionError(f"no live URL: {p.communicate()}")


def test_a_live_run_is_served_to_a_foxglove_client_and_its_results_are_unchanged(tmp_path):
    import struct

    from websockets.sync.client import connect

    from ipmj.output.live import SUBPROTOCOL

    args = ["run", "--controller", "lqr", "--duration", "2"]
    p = _ipmj(*args, "--out", str(tmp_path / "live"), "--live", "--port", "0", "--speed", "4", "--wait", "60")
    url = _url(p)
    got: dict[str, list[bytes]] = {}
    with connect(url, subprotocols=[SUBPROTOCOL], open_timeout=30) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        ops, advertised = [], None
        while advertised is None:
            m = json.loads(ws.recv(timeout=30))
            ops.append(m["op"])
            if m["op"] == "advertise":
                advertised = {c["id"]: c for c in m["channels"]}
        assert ops[0] == "serverInfo"
        topics = {c["topic"]: c for c in advertised.values()}
        assert set(topics) == {"/state", "/control", "/status", "/log", "/scene"}
        assert topics["/scene"]["schemaName"] == "foxglove.SceneUpdate" and topics["/scene"]["encoding"] == "protobuf"
        wanted = [topics["/state"]["id"], topics["/scene"]["id"]]
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": i, "channelId": c} for i, c in enumerate(wanted)]}))
        deadline = time.monotonic() + 60
        while (len(got.get("/state", [])) < 1 or len(got.get("/scene", [])) < 1) and time.monotonic() < deadline:
            m = ws.recv(timeout=60)
            if isinstance(m, bytes):
                opcode, sub, _ = struct.unpack_from("<BIQ", m)
                assert opcode == 1
                got.setdefault(advertised[wanted[sub]]["topic"], []).append(m[13:])
    # the client left mid-run: one line, and the run goes on to its end
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 0, stderr
    assert re.search(r"live: client \d+ left; the run goes on", stderr) and "Traceback" not in stderr
    scene = SceneUpdate()
    scene.ParseFromString(got["/scene"][0])
    assert scene.entities[0].id == "cartpole"
    assert struct.unpack("<d", got["/state"][0][1:9])[0] >= 0.0  # field 1 of ipmj.State: t
    # the same run without --live: the same indices
    plain = _ipmj(*args, "--out", str(tmp_path / "plain"))
    assert plain.wait(timeout=120) == 0
    live_json = json.loads(next((tmp_path / "live").glob("*.json")).read_text())
    plain_json = json.loads(next((tmp_path / "plain").glob("*.json")).read_text())
    assert live_json["measures"] == plain_json["measures"] and live_json["status"] == plain_json["status"]


def test_a_port_in_use_is_one_line_before_the_run(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        p = _ipmj("run", "--controller", "lqr", "--out", str(tmp_path), "--live", "--port", str(port))
        _, stderr = p.communicate(timeout=120)
    assert p.returncode == 2
    assert stderr.count("\n") == 1 and f"127.0.0.1:{port}" in stderr and "in use" in stderr, stderr
    assert not list(tmp_path.iterdir())  # nothing ran


def test_live_options_need_live(tmp_path):
    p = _ipmj("run", "--out", str(tmp_path), "--speed", "2")
    _, stderr = p.communicate(timeout=120)
    assert p.returncode == 2 and stderr == "ipmj run: error: --speed needs --live\n"
