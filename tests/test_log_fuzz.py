"""Property-based tests (hypothesis) of reading damaged logs: random truncations, bit flips,
byte insertions and deletions never make ``read`` or ``info`` raise anything but the log's own
errors (``ipmj.log.LogError``), and each kind of damage is reported as what it is.

Deterministic: ``derandomize=True`` draws the same examples on every run, and no example
database is kept.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
import zstandard
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Chunk

from ipmj import log

from ipmj.paper import printed as paper
from ipmj.controllers.lqr import LQRController, lqr_design
from ipmj.plant.equations import linearise
from ipmj.log.mcap_writer import record_bytes
from ipmj.plant.parameters import TABLE_I
from ipmj.plant.mjcf import CartPolePlant
from ipmj.problem.tasks import Step
from ipmj.loop.simulation import Run, simulate

FUZZ = settings(max_examples=200, derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _small_run() -> Run:
    """0.2 s of velocity LQR: 200 ticks, one internal signal, a model attachment."""
    lin = linearise(TABLE_I, "hanging")
    d = lqr_design(lin, paper.LQR_Q_DIAG, paper.LQR_R)
    return simulate(CartPolePlant(configuration="hanging"), LQRController(d.K, task_output="velocity"),
                    reference=Step(0.3), duration=0.2, seed=5, metadata={"case": "fuzz"})


RUN = _small_run()


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


@pytest.fixture(scope="module")
def original(folder) -> bytes:
    """The log in 40-tick chunks (5 chunks, ~20 KB)."""
    return log.write(RUN, folder / "original.mcap", chunk_ticks=40).read_bytes()


def _outcomes(path: Path) -> dict[str, object]:
    """Every way of reading ``path``: a Run or LogInfo, or the LogError raised. Any other
    exception fails the test that called it."""
    calls = {
        "read": lambda: log.read(path),
        "read_no_crc": lambda: log.read(path, check_crcs=False),
        "read_incomplete": lambda: log.read(path, allow_incomplete=True),
        "read_no_crc_incomplete": lambda: log.read(path, check_crcs=False, allow_incomplete=True),
        "info": lambda: log.info(path),
        "info_no_crc": lambda: log.info(path, check_crcs=False),
    }
    out: dict[str, object] = {}
    for name, call in calls.items():
        try:
            out[name] = call()
        except log.LogError as exc:
            out[name] = exc
    return out


def _damaged(folder: Path, data: bytes) -> Path:
    path = folder / "damaged.mcap"
    path.write_bytes(data)
    return path


def _is_prefix(part: Run) -> bool:
    n = len(part)
    return (0 < n <= len(RUN) and part.status == "incomplete"
            and part.time.tobytes() == RUN.time[:n].tobytes()
            and part.state.tobytes() == RUN.state[:n].tobytes()
            and part.internals.tobytes() == RUN.internals[:n].tobytes()
            and part.metadata == RUN.metadata and part.model_xml == RUN.model_xml)


def test_the_original_reads_back(original, folder):
    out = _outcomes(_damaged(folder, original))
    assert all(out[k].equals(RUN) for k in out if k.startswith("read"))
    assert out["info"].complete and out["info"].samples == len(RUN)


@FUZZ
@given(data=st.data())
def test_truncations_read_as_incomplete_prefixes(original, folder, data):
    cut = data.draw(st.integers(0, len(original) - 1), label="cut")
    out = _outcomes(_damaged(folder, original[:cut]))
    for name, got in out.items():
        if name.startswith("info"):
            assert not got.complete and got.size_bytes == cut
        elif isinstance(got, Run):  # allow_incomplete: a prefix of the run, whole chunks
            assert "incomplete" in name and _is_prefix(got) and len(got) % 40 == 0
        else:
            assert type(got) is log.IncompleteLogError, got
            assert got.partial_run is None or _is_prefix(got.partial_run)


_FLIPS = st.lists(st.tuples(st.integers(0, 10**9), st.integers(0, 7)), min_size=1, max_size=8,
                  unique_by=lambda f: f)


def _flipped(original: bytes, flips: list[tuple[int, int]]) -> bytes:
    bad = bytearray(original)
    for where, bit in {(w % len(original), b) for w, b in flips}:
        bad[where] ^= 1 << bit
    return bytes(bad)


@FUZZ
@given(flips=_FLIPS)
def test_bit_flips_are_always_caught_with_crcs(original, folder, flips):
    damaged = _flipped(original, flips)
    out = _outcomes(_damaged(folder, damaged))
    if damaged == original:  # flips that cancel out
        return
    for name in ("read", "read_incomplete"):
        assert isinstance(out[name], log.LogError), (name, out[name])
    # whatever else happened, it was a Run, a LogInfo or a LogError (_outcomes let nothing else by)


@FUZZ
@given(flips=_FLIPS, cut=st.integers(0, 10**9))
def test_bit_flips_in_a_truncated_log_raise_only_log_errors(original, folder, flips, cut):
    damaged = _flipped(original, flips)[: cut % (len(original) + 1)]
    out = _outcomes(_damaged(folder, damaged))
    for name, got in out.items():
        if name.startswith("read") and isinstance(got, Run):
            # a run read from damaged bytes has the logged length at most
            assert len(got) <= len(RUN), name


_EDITS = st.lists(
    st.tuples(st.integers(0, 10**9), st.sampled_from(["insert", "delete"]), st.binary(min_size=1, max_size=16)),
    min_size=1, max_size=6)


@FUZZ
@given(edits=_EDITS)
def test_inserted_and_deleted_bytes_raise_only_log_errors(original, folder, edits):
    damaged = bytearray(original)
    for where, what, blob in edits:
        at = where % (len(damaged) + 1)
        if what == "insert":
            damaged[at:at] = blob
        else:
            del damaged[at: at + len(blob)]
    out = _outcomes(_damaged(folder, bytes(damaged)))
    if bytes(damaged) != original:
        # a shifted record breaks the data-section CRC, or the chain of records to the footer
        assert isinstance(out["read"], log.LogError), out["read"]


@FUZZ
@given(junk=st.binary(min_size=0, max_size=600), keep=st.integers(0, 600))
def test_arbitrary_bytes_after_a_valid_start_raise_only_log_errors(original, folder, junk, keep):
    """A real beginning (magic, header, schemas...) followed by arbitrary bytes: records of
    every opcode with arbitrary lengths and contents."""
    out = _outcomes(_damaged(folder, original[:keep] + junk))
    assert isinstance(out["read"], log.LogError)


def _framed(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


_OPCODES = st.sampled_from([int(op) for op in Opcode] + [0x00, 0x42, 0x80, 0xFF])
_RECORDS = st.lists(st.tuples(_OPCODES, st.binary(max_size=120)), max_size=8)


@st.composite
def _chunks(draw) -> bytes:
    """A Chunk record around arbitrary framed records, its size, CRC and compression honest or not."""
    content = b"".join(_framed(op, body) for op, body in draw(_RECORDS))
    compression = draw(st.sampled_from(["zstd", "", "lz4", "zstd\x00"]))
    data = zstandard.ZstdCompressor(write_content_size=draw(st.booleans())).compress(content) \
        if compression.startswith("zstd") else content
    size = draw(st.one_of(st.just(len(content)), st.integers(0, 2**64 - 1)))
    crc = draw(st.one_of(st.just(zlib.crc32(content)), st.just(0), st.integers(0, 2**32 - 1)))
    return record_bytes(Chunk(compression=compression, data=data, message_start_time=0, message_end_time=0,
                              uncompressed_crc=crc, uncompressed_size=size))


@FUZZ
@given(parts=st.lists(st.one_of(_chunks(), _RECORDS.map(lambda rs: b"".join(_framed(o, b) for o, b in rs))),
                      min_size=1, max_size=4), tail=st.booleans())
def test_crafted_records_raise_only_log_errors(original, folder, parts, tail):
    """The log's real beginning (up to its first chunk), then records of every opcode with
    arbitrary contents and chunks with arbitrary claims, with or without the real end."""
    with open(folder / "original.mcap", "rb") as f:
        head = original[: make_reader(f).get_summary().chunk_indexes[0].chunk_start_offset]
    body = b"".join(parts)
    out = _outcomes(_damaged(folder, head + body + (original[-45:] if tail else b"")))
    assert isinstance(out["read"], log.LogError)


def _kind(outcome: object) -> str:
    for cls in (log.IncompleteLogError, log.LogCorruptError, log.LogFormatError, Run, log.LogInfo):
        if isinstance(outcome, cls):
            return cls.__name__
    return type(outcome).__name__


def test_the_damage_reaches_every_kind_of_outcome(original, folder):
    """Damage of the kinds above is not all reported one way: seeded single flips in cut
    files give each outcome."""
    rng = np.random.default_rng(3)
    kinds = set()
    for _ in range(150):
        flips = [(int(rng.integers(len(original))), int(rng.integers(8)))]
        got = _outcomes(_damaged(folder, _flipped(original, flips)[: int(rng.integers(len(original)))]))
        kinds |= {_kind(v) for v in got.values()}
    assert kinds == {"IncompleteLogError", "LogCorruptError", "LogFormatError", "Run", "LogInfo"}
