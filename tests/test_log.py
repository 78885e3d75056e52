"""Run logs in MCAP (ipmj.log): round trips bit for bit, truncation, corruption, bad paths, CLI."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import struct
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
import zstandard
from mcap.reader import make_reader
from mcap.stream_reader import CRCValidationError, StreamReader

import ipmj
from ipmj import log
from ipmj.paper import printed as paper
from ipmj.cli import main
from ipmj.controllers.lqr import LQRController, lqr_design, reference_gain
from ipmj.plant.equations import linearise
from ipmj.plant.parameters import TABLE_I
from ipmj.plant.mjcf import CartPolePlant
from ipmj.problem.tasks import Step
from ipmj.loop.simulation import Run, simulate

ARRAYS = ("time", "state", "reference", "force_commanded", "force_applied", "disturbance", "internals")


def _lqr(configuration: str = "hanging", output: str = "position") -> LQRController:
    lin = linearise(TABLE_I, configuration)
    d = lqr_design(lin, paper.LQR_Q_DIAG, paper.LQR_R)
    if output == "velocity":
        return LQRController(d.K, task_output="velocity")
    return LQRController(d.K, N=reference_gain(lin, d.K, 2))


@pytest.fixture(scope="module")
def edited():
    """A 2 s LQR position step on a plant with a longer pendulum and heavier cart."""
    plant = CartPolePlant(configuration="hanging")
    plant.set_params(TABLE_I.scaled(l=1.05, M=1.15))
    run = simulate(plant, _lqr(), reference=Step(0.3), duration=2.0, seed=1, metadata={"condition": "edited"})
    return plant, run


@pytest.fixture(scope="module")
def velocity_run() -> Run:
    """A run whose controller has an internal signal."""
    return simulate(CartPolePlant(configuration="hanging"), _lqr(output="velocity"), reference=Step(0.3),
                    duration=0.5, seed=2)


@pytest.fixture(scope="module")
def fallen_run() -> Run:
    """No feedback on the upright pendulum: it falls, and the last sample has NaN forces."""
    run = simulate(CartPolePlant(configuration="upright"), LQRController(np.zeros(4)), reference=Step(0.0),
                   duration=3.0, seed=3, initial_state=np.array([0.2, 0.0, 0.0, 0.0]))
    assert run.status == "fell" and np.isnan(run.force_applied[-1])
    return run


@pytest.fixture(scope="module")
def chunked_log(edited, tmp_path_factory) -> Path:
    """The edited run written in 100-tick chunks (20 chunks)."""
    return log.write(edited[1], tmp_path_factory.mktemp("log") / "run.mcap", chunk_ticks=100)


def _assert_prefix(part: Run, full: Run) -> None:
    n = len(part)
    assert 0 < n <= len(full)
    for f in ARRAYS:
        a, b = getattr(part, f), getattr(full, f)[:n]
        assert a.shape == b.shape and a.dtype == b.dtype, f
        # bit for bit: compare the bytes, NaN payloads included
        assert a.tobytes() == np.ascontiguousarray(b).tobytes(), f
    assert part.status == "incomplete" and "incomplete log" in part.reason
    assert np.all(np.isnan(part.final_state))  # unknown, not invented
    assert part.end_time == full.time[n - 1]
    assert part.metadata == full.metadata and part.internal_names == full.internal_names
    assert part.model_xml == full.model_xml


# --- round trips ---------------------------------------------------------------------------


def test_round_trip_is_bit_exact_with_metadata_and_model(edited, tmp_path):
    plant, run = edited
    path = log.write(run, tmp_path / "run.mcap")
    back = log.read(path)
    assert back.equals(run)
    assert back.metadata == run.metadata and back.metadata["condition"] == "edited"
    assert back.model_xml == run.model_xml
    # The attachment recompiles to the model that was simulated (edited in place).
    model = mujoco.MjModel.from_xml_string(back.model_xml)
    for name in ("body_mass", "body_ipos", "geom_size", "geom_pos", "body_inertia"):
        np.testing.assert_allclose(getattr(model, name), getattr(plant.model, name), rtol=1e-12, atol=0)
    np.testing.assert_array_equal(model.opt.gravity, plant.model.opt.gravity)
    assert model.geom("rod").size[1] == pytest.approx(TABLE_I.l * 1.05 / 2)


def test_round_trip_with_internal_signals(velocity_run, tmp_path):
    assert velocity_run.internal_names == ("lqr_reference_position",)
    back = log.read(log.write(velocity_run, tmp_path / "v.mcap"))
    assert back.equals(velocity_run) and back.internals.shape == (len(velocity_run), 1)


def test_fallen_run_round_trips_with_nan(fallen_run, tmp_path):
    back = log.read(log.write(fallen_run, tmp_path / "fell.mcap"))
    assert back.equals(fallen_run)
    assert back.status == "fell" and back.reason == fallen_run.reason
    assert np.isnan(back.force_commanded[-1]) and np.isnan(back.force_applied[-1])


def test_non_finite_values_round_trip(velocity_run, tmp_path):
    state = velocity_run.state.copy()
    state[3] = [np.inf, -np.inf, np.nan, -0.0]
    weird = dataclasses.replace(velocity_run, state=state, status="diverged", reason="test",
                                final_state=np.array([np.nan, np.inf, -np.inf, 5e-324]))
    back = log.read(log.write(weird, tmp_path / "w.mcap"))
    assert back.equals(weird)
    assert np.signbit(back.state[3, 3]) and back.final_state[3] == 5e-324


def test_metadata_records_and_versions(edited, tmp_path):
    path = log.write(edited[1], tmp_path / "run.mcap")
    i = log.info(path)
    assert i.complete and i.status == "completed" and i.samples == len(edited[1])
    v = i.metadata["versions"]
    assert v["ipmj"] == ipmj.__version__ and v["mujoco"] == mujoco.__version__ and v["numpy"] == np.__version__
    assert v["python"] and v["platform"]
    run_md = i.metadata["ipmj.loop.record"]
    assert run_md["configuration"] == "hanging"  # strings as they are
    assert json.loads(run_md["controller"])["name"] == "lqr"  # nested values as JSON
    assert json.loads(run_md["params"])["l"] == pytest.approx(TABLE_I.l * 1.05)
    assert i.attachments == (("model.xml", "application/xml", len(edited[1].model_xml.encode())),)


def test_mcap_library_reads_the_log(edited, tmp_path):
    run = edited[1]
    path = log.write(run, tmp_path / "run.mcap", chunk_ticks=300)
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == {"/state", "/control", "/status", "/log", "/scene"}
        counts = summary.statistics.channel_message_counts
        assert counts[topics["/state"].id] == counts[topics["/control"].id] == len(run)
        assert counts[topics["/status"].id] == counts[topics["/log"].id] == 2
        assert counts[topics["/scene"].id] == 100  # 2 s at 50 frames per second
        assert summary.schemas[topics["/scene"].schema_id].name == "foxglove.SceneUpdate"
        assert summary.statistics.chunk_count == len(summary.chunk_indexes) == 7
        assert summary.schemas[topics["/state"].schema_id].encoding == "protobuf"
        assert topics["/state"].message_encoding == "protobuf"
        state_schema = summary.schemas[topics["/state"].schema_id]
        state = [(m.log_time, m.data) for _, c, m in reader.iter_messages(topics=["/state"])]
        status = [json.loads(m.data) for _, c, m in reader.iter_messages(topics=["/status"])]
        assert [a.name for a in reader.iter_attachments()] == ["model.xml"]
        assert {m.name for m in reader.iter_metadata()} == {"ipmj.log", "ipmj.loop.record", "versions"}
    # simulated time in ns; protobuf fields 1-5 (tag, 8 bytes): t, theta, theta_dot, x, x_dot
    assert [t for t, _ in state] == [round(t * 1e9) for t in run.time]
    k = 777
    assert state[k][1][0::9] == bytes([0x09, 0x11, 0x19, 0x21, 0x29])
    assert struct.unpack("<5d", b"".join(state[k][1][1 + 9 * i: 9 + 9 * i] for i in range(5))) == (
        run.time[k], *run.state[k])
    # Google's protobuf runtime, from the schema in the file alone, decodes the same numbers.
    message = _message_class(state_schema.name, state_schema.data)()
    message.ParseFromString(state[k][1])
    assert (message.t, message.theta, message.theta_dot, message.x, message.x_dot) == (
        run.time[k], *run.state[k])
    assert status[0]["event"] == "start" and status[1]["status"] == "completed" and status[1]["time"] == 2.0
    with open(path, "rb") as f:  # the streaming reader checks the data-section CRC too
        assert sum(1 for _ in StreamReader(f, validate_crcs=True).records) > 2 * len(run)


def test_a_message_record_packed_directly_is_the_mcap_library_s():
    from mcap.records import Message

    from ipmj.log.mcap_writer import message_record, record_bytes

    for channel, seq, lt, data in ((1, 0, 0, b""), (7, 123456, 2**62 + 5, b"\x00\xff" * 300)):
        assert message_record(channel, seq, lt, data) == record_bytes(
            Message(channel_id=channel, sequence=seq, log_time=lt, publish_time=lt, data=data))


def _message_class(full_name: str, file_descriptor_set: bytes):
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(file_descriptor_set)
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(full_name))


def test_protobuf_runtime_decodes_controller_internals(tmp_path):
    from ipmj.runs.scenario import Scenario, run_scenario

    run = run_scenario(Scenario(controller="hybrid", task="balance", configuration="upright", duration=0.3))
    assert len(run.internal_names) > 15  # two-byte tags from field 16 on
    path = log.write(run, tmp_path / "hybrid.mcap")
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        (channel,) = [c for c in summary.channels.values() if c.topic == "/controller/internals"]
        schema = summary.schemas[channel.schema_id]
        cls = _message_class(schema.name, schema.data)
        fields = [f.name for f in cls.DESCRIPTOR.fields]
        assert [f.number for f in cls.DESCRIPTOR.fields] == list(range(1, len(fields) + 1))
        for k, (_, _, m) in enumerate(reader.iter_messages(topics=["/controller/internals"])):
            msg = cls.FromString(m.data)
            got = np.array([getattr(msg, name) for name in fields])
            assert np.array_equal(got, run.internals[k], equal_nan=True)
    assert k == len(run) - 1


# --- truncation and corruption -------------------------------------------------------------


@pytest.mark.parametrize("fraction", [0.25, 0.5, 0.9])
def test_truncated_file_reads_as_incomplete_prefix(edited, chunked_log, tmp_path, fraction):
    full = edited[1]
    data = chunked_log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(log.IncompleteLogError, match="incomplete log") as err:
        log.read(cut)
    part = err.value.partial_run
    _assert_prefix(part, full)
    assert len(part) % 100 == 0 and len(part) < len(full)  # whole chunks only
    assert log.read(cut, allow_incomplete=True).equals(part)
    assert not log.info(cut).complete


def test_file_cut_before_any_tick_is_never_read_as_empty(chunked_log, tmp_path):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(chunked_log.read_bytes()[:300])
    for allow in (False, True):
        with pytest.raises(log.IncompleteLogError, match="no complete tick") as err:
            log.read(cut, allow_incomplete=allow)
        assert err.value.partial_run is None


#: A writer that never ends its log: it writes every chunk but the last (paced, so that the
#: kill usually lands part-way through them), then waits to be killed. However late the kill
#: comes (a loaded machine), the log is cut short before its end.
_WRITER = """
import sys, time
import numpy as np
from ipmj.log import RunLogger
{make}
time_, state, control, internals = make()
with RunLogger(sys.argv[1], internal_names=("a", "b"), metadata={{"seed": 7}}, model_xml="<mujoco/>",
               chunk_ticks=50) as logger:
    for k in range(0, len(time_) - 50, 50):
        s = slice(k, k + 50)
        logger.append(time_[s], state[s], *control[s].T, internals[s])
        logger.flush()
        print(k, flush=True)
        time.sleep(0.02)
    sys.stdin.read()  # until killed
    logger.end(status="completed", reason="", end_time=len(time_) * 1e-3, final_state=state[-1])
"""

_MAKE = """
def make():
    rng = np.random.default_rng(7)
    n = 5000
    state = rng.normal(size=(n, 4))
    state[::97, 1] = np.nan
    return np.arange(n) * 1e-3, state, rng.normal(size=(n, 4)), rng.normal(size=(n, 2))
"""


def test_killed_writer_reads_as_incomplete_prefix(tmp_path):
    """A SIGKILLed writer leaves its log only under its temporary name, which reads back as the
    complete prefix; the final name never appears, and the dead writer's temporary is swept."""
    path = tmp_path / "killed.mcap"
    env = dict(os.environ, PYTHONPATH=str(Path(ipmj.__file__).resolve().parent.parent))
    proc = subprocess.Popen([sys.executable, "-c", _WRITER.format(make=_MAKE), str(path)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    try:
        for _ in range(5):  # five chunks flushed (a writer that ends instead fails the test)
            if not proc.stdout.readline():
                pytest.fail(f"the writer exited early: {proc.stderr.read().decode()}")
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
        proc.stdin.close()
        proc.stdout.close()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    assert not path.exists()
    (partial,) = tmp_path.glob(".killed.mcap.*.partial")
    with pytest.raises(log.IncompleteLogError) as err:
        log.read(partial)
    part = err.value.partial_run
    ns: dict = {"np": np}
    exec(_MAKE, ns)
    t, state, control, internals = ns["make"]()
    n = len(part)
    assert 250 <= n < len(t) and n % 50 == 0
    assert part.time.tobytes() == t[:n].tobytes() and part.state.tobytes() == state[:n].tobytes()
    assert part.reference.tobytes() == control[:n, 0].tobytes()
    assert part.disturbance.tobytes() == control[:n, 3].tobytes()
    assert part.internals.tobytes() == internals[:n].tobytes() and part.internal_names == ("a", "b")
    assert part.status == "incomplete" and part.metadata == {"seed": 7} and part.model_xml == "<mujoco/>"
    assert not log.info(partial).complete
    assert ipmj.files.remove_partials(tmp_path) == [partial] and list(tmp_path.iterdir()) == []


def _chunk_spans(path: Path) -> list[tuple[int, int]]:
    with open(path, "rb") as f:
        return [(c.chunk_start_offset, c.chunk_length) for c in make_reader(f).get_summary().chunk_indexes]


def test_flipped_byte_in_a_chunk_is_caught(chunked_log, tmp_path):
    data = chunked_log.read_bytes()
    for start, length in _chunk_spans(chunked_log)[1:4]:
        bad = bytearray(data)
        bad[start + length // 2] ^= 0x10
        path = tmp_path / "bad.mcap"
        path.write_bytes(bytes(bad))
        with pytest.raises(log.LogCorruptError, match=rf"chunk at byte {start}: (CRC mismatch|cannot decompress)"):
            log.read(path)
        with pytest.raises((CRCValidationError, zstandard.ZstdError)):  # mcap's own reader refuses it too
            with open(path, "rb") as f:
                for _ in make_reader(f, validate_crcs=True).iter_messages():
                    pass
    # a flipped byte outside the chunks (in a message index) is caught by the data-section CRC
    start, length = _chunk_spans(chunked_log)[0]
    bad = bytearray(data)
    bad[start + length + 20] ^= 0x01
    path.write_bytes(bytes(bad))
    with pytest.raises(log.LogCorruptError, match="data section CRC"):
        log.read(path)
    assert len(log.read(path, check_crcs=False)) == 2000


def test_any_flipped_bit_is_reported_as_damage(chunked_log, tmp_path):
    """Single-bit flips at seeded positions, half of them in the schemas, channels and metadata
    before the first chunk (records that no CRC covers until the data end). With CRCs every one
    is refused as damage, never as truncation; without, the reader raises nothing but a
    LogError (or returns a run)."""
    data = chunked_log.read_bytes()
    first_chunk = _chunk_spans(chunked_log)[0][0]
    with open(chunked_log, "rb") as f:
        (model,) = make_reader(f).get_summary().attachment_indexes
    header = np.setdiff1d(np.arange(first_chunk), np.arange(model.offset, model.offset + model.length))
    rng = np.random.default_rng(11)
    positions = np.concatenate([rng.choice(header, 40, replace=False),
                                rng.choice(np.arange(first_chunk, len(data)), 40, replace=False)])
    path = tmp_path / "flipped.mcap"
    for pos in positions:
        bad = bytearray(data)
        bad[pos] ^= 1 << int(rng.integers(8))
        path.write_bytes(bytes(bad))
        with pytest.raises((log.LogCorruptError, log.LogFormatError)):
            log.read(path)
        with pytest.raises((log.LogCorruptError, log.LogFormatError)):
            log.info(path)
        try:
            log.read(path, check_crcs=False)
            log.info(path, check_crcs=False)
        except log.LogError:
            pass


def test_protobuf_schemas_are_file_descriptor_sets_named_by_their_message(velocity_run, tmp_path):
    from google.protobuf import descriptor_pb2

    path = log.write(velocity_run, tmp_path / "v.mcap")
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    protobuf = {c.topic: c for c in summary.channels.values() if c.message_encoding == "protobuf"}
    assert set(protobuf) == {"/state", "/control", "/controller/internals", "/scene", "/log"}
    # Foxglove's own schemas: their files and every file they import, each after its imports.
    for topic, name in (("/scene", "foxglove.SceneUpdate"), ("/log", "foxglove.Log")):
        schema = summary.schemas[protobuf.pop(topic).schema_id]
        files = descriptor_pb2.FileDescriptorSet.FromString(schema.data).file
        assert schema.name == name and files[-1].name == f"foxglove/{name.split('.')[1]}.proto"
        names = [f.name for f in files]
        assert all(names.index(d) < names.index(f.name) for f in files for d in f.dependency)
    double = descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE
    for channel in protobuf.values():
        schema = summary.schemas[channel.schema_id]
        (file,) = descriptor_pb2.FileDescriptorSet.FromString(schema.data).file
        (message,) = file.message_type
        assert schema.encoding == "protobuf" and file.syntax == "proto3"
        assert schema.name == f"{file.package}.{message.name}"  # how Foxglove finds the message
        assert [(f.name, f.number, f.type) for f in message.field] == [
            (name, i + 1, double) for i, name in enumerate(channel.metadata["fields"].split(","))]
    assert protobuf["/state"].metadata["fields"] == "t,theta,theta_dot,x,x_dot"
    assert summary.schemas[protobuf["/state"].schema_id].name == "ipmj.State"


def test_not_a_log(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"hello world, not mcap")
    with pytest.raises(log.LogFormatError, match="not an MCAP file"):
        log.read(p)
    with pytest.raises(log.LogFormatError, match="no such log"):
        log.read(tmp_path / "missing.mcap")


# --- writing: paths and exit paths -----------------------------------------------------------


def test_bad_output_paths_fail_clearly_before_anything_is_written(velocity_run, tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        log.check_writable(tmp_path / "no" / "such" / "run.mcap")
    with pytest.raises(ValueError, match="is a directory"):
        log.check_writable(tmp_path)
    (tmp_path / "file.txt").write_text("x")
    with pytest.raises(ValueError, match="is not a directory"):
        log.check_writable(tmp_path / "file.txt" / "run.mcap")
    with pytest.raises(ValueError, match="does not exist"):
        log.write(velocity_run, tmp_path / "missing" / "run.mcap")
    with pytest.raises(TypeError, match="not JSON-serialisable"):
        log.write(dataclasses.replace(velocity_run, metadata={"x": object()}), tmp_path / "md.mcap")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt"]
    assert log.check_writable(tmp_path / "ok.mcap") == tmp_path / "ok.mcap"
    assert not (tmp_path / "ok.mcap").exists()


def _logger(path: Path, run: Run) -> log.RunLogger:
    logger = log.RunLogger(path, internal_names=run.internal_names, metadata=run.metadata,
                           model_xml=run.model_xml, chunk_ticks=100)
    logger.append(run.time[:250], run.state[:250], run.reference[:250], run.force_commanded[:250],
                  run.force_applied[:250], run.disturbance[:250], run.internals[:250])
    return logger


def test_logger_closed_before_the_end_reads_as_incomplete(velocity_run, tmp_path):
    path = tmp_path / "closed.mcap"
    _logger(path, velocity_run).close()
    assert path.read_bytes().endswith(b"\x89MCAP0\r\n")  # summary and footer written
    with pytest.raises(log.IncompleteLogError, match="closed before the run ended") as err:
        log.read(path)
    _assert_prefix(err.value.partial_run, velocity_run)
    assert len(err.value.partial_run) == 250


def test_logger_abandoned_by_a_raising_caller_replaces_nothing(velocity_run, tmp_path):
    path = tmp_path / "raised.mcap"
    path.write_bytes(b"old content")
    with pytest.raises(RuntimeError, match="boom"):
        with _logger(path, velocity_run) as logger:
            logger.flush()
            assert logger.partial_path.parent == tmp_path and logger.partial_path.stat().st_size > 1000
            assert path.read_bytes() == b"old content"  # while it writes, path keeps the old file
            raise RuntimeError("boom")
    assert path.read_bytes() == b"old content"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["raised.mcap"]  # no temporary left


def test_log_appears_whole_only_when_finished(velocity_run, tmp_path):
    path = tmp_path / "new.mcap"
    logger = _logger(path, velocity_run)
    logger.flush()
    assert not path.exists() and logger.partial_path.name.startswith(".new.mcap.")
    run = velocity_run
    logger.append(run.time[250:], run.state[250:], run.reference[250:], run.force_commanded[250:],
                  run.force_applied[250:], run.disturbance[250:], run.internals[250:])
    logger.end(status=run.status, reason=run.reason, end_time=run.end_time, final_state=run.final_state)
    assert not path.exists()
    logger.close()
    assert log.read(path).equals(run) and not logger.partial_path.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["new.mcap"]
    logger.close()  # idempotent
    with pytest.raises(ValueError, match="is closed"):
        logger.flush()


@pytest.mark.parametrize("where", ["chunk", "summary", "rename"])
def test_write_failing_part_way_leaves_the_old_log(velocity_run, tmp_path, monkeypatch, where):
    """A full disk while writing a chunk or the summary, or a failed rename: the error
    propagates, the old log at path is untouched and no temporary is left."""
    import errno

    from ipmj.log import mcap_writer

    path = log.write(velocity_run, tmp_path / "run.mcap")
    old = path.read_bytes()
    calls = []

    def full_disk(*args, **kwargs):
        calls.append(1)
        if where != "chunk" or len(calls) == 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(*args, **kwargs)

    if where == "rename":
        real = os.replace
        monkeypatch.setattr(os, "replace", full_disk)
    else:
        real = getattr(mcap_writer.McapWriter, "add_chunk" if where == "chunk" else "finish")
        monkeypatch.setattr(mcap_writer.McapWriter, real.__name__,
                            lambda self, *a, **k: full_disk(self, *a, **k))
    with pytest.raises(OSError, match="No space left"):
        log.write(dataclasses.replace(velocity_run, reason="second"), path, chunk_ticks=100)
    monkeypatch.undo()
    assert calls and path.read_bytes() == old and log.read(path).equals(velocity_run)
    assert [p.name for p in tmp_path.iterdir()] == ["run.mcap"]


# --- CLI ---------------------------------------------------------------------------------------


def test_cli_log_summary(chunked_log, tmp_path, capsys):
    assert main(["log", str(chunked_log)]) == 0
    out = capsys.readouterr().out
    for text in ("complete", "status:   completed", "/state", "/control", "/status", "2000 messages",
                 "ipmj.loop.record:", "versions:", "model.xml (application/xml", "duration 2 s"):
        assert text in out, text
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(chunked_log.read_bytes()[: chunked_log.stat().st_size // 2])
    assert main(["log", str(cut)]) == 1
    out = capsys.readouterr().out
    assert "INCOMPLETE" in out and "status:   unknown" in out
    assert main(["log", str(tmp_path / "missing.mcap")]) == 2
    assert "no such log" in capsys.readouterr().err
