"""A log is untrusted input (ipmj.log): its model.xml may not reach outside itself, and every
length, count and size in the file is a claim checked before anything is allocated."""

from __future__ import annotations

import dataclasses
import io
import struct
import tracemalloc
import zlib
from pathlib import Path

import mujoco
import pytest
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk

from ipmj import log
from ipmj.cli import main
from ipmj.log.mcap_writer import record_bytes
from ipmj.log.model_guard import check_model_xml
from ipmj.plant.parameters import TABLE_I
from ipmj.plant.mjcf import build_xml
from ipmj.runs.scenario import Scenario, run_scenario


@pytest.fixture(scope="module")
def run():
    """A short replayable run (scenario metadata, model attached)."""
    return run_scenario(Scenario(controller="lqr", task="position", configuration="hanging", duration=0.3))


@pytest.fixture(scope="module")
def small_log(run, tmp_path_factory) -> Path:
    return log.write(run, tmp_path_factory.mktemp("untrusted") / "run.mcap", chunk_ticks=100)


# --- model.xml ------------------------------------------------------------------------------


@pytest.mark.parametrize("scene", [True, False])
def test_shipped_models_pass(scene):
    for params in (TABLE_I, TABLE_I.scaled(l=1.05, M=1.15)):
        xml = build_xml(params, scene=scene)
        assert check_model_xml(xml) is xml


def _with(xml: str, inside: str, extra: str) -> str:
    """``xml`` with ``extra`` inserted at the start of its ``<inside>`` element."""
    head, sep, tail = xml.partition(f"<{inside}>")
    assert sep, inside
    return head + sep + extra + tail


CRAFTED = {
    # case: (where, what is inserted, what the error names)
    "include": ("worldbody", '<include file="{secret}"/>', "<include>"),
    "mesh file": ("asset", '<mesh name="m" file="{secret}"/>', "<mesh file="),
    "texture file": ("asset", '<texture name="t" type="2d" file="/etc/hostname"/>', "<texture file="),
    "cube texture file": ("asset", '<texture name="c" type="cube" fileright="right.png"/>',
                          "<texture fileright="),
    "hfield file": ("asset", '<hfield name="h" file="terrain.png" size="1 1 1 1"/>', "<hfield file="),
    "skin file": ("asset", '<skin name="s" file="skin.skn"/>', "<skin file="),
    "model file": ("asset", '<model name="other" file="other.xml"/>', "<model file="),
    "mesh folder": ("root", '<compiler meshdir="/usr/share"/>',
                    "<compiler meshdir="),
    "asset folder": ("root", '<compiler assetdir="../../"/>',
                     "<compiler assetdir="),
    "plugin": ("root",
               '<extension><plugin plugin="mujoco.elasticity.cable"/></extension>', "<extension>"),
    "body plugin": ("worldbody", '<body name="p"><plugin instance="x"/></body>', "<plugin>"),
    "path value": ("worldbody", '<body name="../../etc/passwd"/>', "looks like a path outside"),
    "uri value": ("worldbody", '<body name="file:///etc/passwd"/>', "looks like a path outside"),
}


def _crafted(case: str, secret: Path) -> str:
    where, extra, _ = CRAFTED[case]
    xml = build_xml()
    if where == "root":
        head, sep, tail = xml.partition(">")  # right after the root's start tag
        return head + sep + extra + tail
    return _with(xml, where, extra.format(secret=secret))


@pytest.fixture()
def secret(tmp_path) -> Path:
    path = tmp_path / "secret.xml"
    path.write_text('<mujoco><geom name="secret" size="1"/></mujoco>')  # its content goes where the include is
    return path


def test_mujoco_would_follow_an_include(secret):
    """The threat is real: MuJoCo reads the file that an include names, from anywhere."""
    model = mujoco.MjModel.from_xml_string(_crafted("include", secret))
    assert model.geom("secret").size[0] == 1.0
    with pytest.raises(log.UnsafeModelError, match="<include> includes another file"):
        check_model_xml(_crafted("include", secret))


@pytest.mark.parametrize("case", sorted(CRAFTED))
def test_crafted_models_are_refused_by_read(case, run, secret, tmp_path):
    xml = _crafted(case, secret)
    with pytest.raises(log.UnsafeModelError) as err:
        check_model_xml(xml)
    message = str(err.value)
    assert CRAFTED[case][2] in message and "\n" not in message and "line " in message
    path = log.write(dataclasses.replace(run, model_xml_source=xml), tmp_path / "crafted.mcap", chunk_ticks=100)
    with pytest.raises(log.UnsafeModelError, match="crafted.mcap: model.xml: line"):
        log.read(path)
    cut = tmp_path / "cut.mcap"  # an incomplete log's model is checked the same way
    cut.write_bytes(path.read_bytes()[: path.stat().st_size * 2 // 3])
    with pytest.raises(log.UnsafeModelError):
        log.read(cut, allow_incomplete=True)
    assert isinstance(err.value, log.LogFormatError) and isinstance(err.value, ValueError)


BILLION_LAUGHS = (
    '<?xml version="1.0"?>\n<!DOCTYPE mujoco [\n <!ENTITY a "aaaaaaaaaa">\n'
    + "".join(f' <!ENTITY {chr(98 + i)} "{("&" + chr(97 + i) + ";") * 10}">\n' for i in range(8))
    + ']>\n<mujoco model="&i;"/>\n'
)


@pytest.mark.parametrize("xml, message", [
    (BILLION_LAUGHS, "DOCTYPE"),
    ('<!DOCTYPE mujoco SYSTEM "/etc/passwd"><mujoco/>', "DOCTYPE"),
    ('<mujoco model="&undefined;"/>', "not well-formed XML"),
    ("<mujoco><worldbody>", "not well-formed XML"),
    ("", "not well-formed XML"),
    ("<robot/>", "the root element is <robot>, not <mujoco>"),
])
def test_doctypes_entities_and_bad_xml_are_refused(xml, message):
    with pytest.raises(log.UnsafeModelError, match=message) as err:
        check_model_xml(xml)
    assert "\n" not in str(err.value)


def test_cli_replay_and_video_refuse_a_crafted_model(run, secret, tmp_path, capsys):
    path = log.write(dataclasses.replace(run, model_xml_source=_crafted("include", secret)),
                     tmp_path / "crafted.mcap")
    assert main(["replay", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ipmj replay: error:") and "<include> includes another file" in err
    assert "\n" not in err
    out = tmp_path / "x.mp4"
    assert main(["video", str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ipmj video: error:") and "<include>" in err and "\n" not in err
    assert not out.exists()


# --- length claims ----------------------------------------------------------------------------


def _peak_bytes(fn) -> tuple[BaseException | None, int]:
    """What ``fn()`` raised, and the peak of Python-tracked allocations while it ran, bytes."""
    tracemalloc.start()
    try:
        fn()
        raised = None
    except BaseException as exc:  # noqa: BLE001 - the test looks at it
        raised = exc
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return raised, peak


def _refused_cheaply(path: Path, match: str) -> None:
    for crcs in (True, False):
        for fn in (lambda: log.read(path, check_crcs=crcs, allow_incomplete=True),
                   lambda: log.info(path, check_crcs=crcs)):
            raised, peak = _peak_bytes(fn)
            assert isinstance(raised, log.LogCorruptError), raised
            # nothing beyond a few copies of the file: the claims are 2 GiB and more
            assert peak < 10 * path.stat().st_size + (4 << 20), peak
            assert match in str(raised)


def _first_chunk(path: Path) -> tuple[int, int]:
    with open(path, "rb") as f:
        c = make_reader(f).get_summary().chunk_indexes[0]
    return c.chunk_start_offset, c.chunk_length


def _spliced(small_log: Path, tmp_path: Path, chunk: bytes) -> Path:
    data = small_log.read_bytes()
    start, length = _first_chunk(small_log)
    path = tmp_path / "crafted.mcap"
    path.write_bytes(data[:start] + chunk + data[start + length:])
    return path


def _parsed_chunk(small_log: Path) -> Chunk:
    start, length = _first_chunk(small_log)
    body = small_log.read_bytes()[start + 9: start + length]
    return Chunk.read(ReadDataStream(io.BytesIO(body)))


@pytest.mark.parametrize("claim", [2**62, 2**63 + 5, 2**41])
def test_a_record_claiming_more_than_any_log_holds_is_damage(small_log, tmp_path, claim):
    data = bytearray(small_log.read_bytes())
    path = tmp_path / "header.mcap"
    data[9:17] = struct.pack("<Q", claim)  # the Header record, right after the magic
    path.write_bytes(bytes(data))
    _refused_cheaply(path, f"claims {claim} bytes")
    path.write_bytes(bytes(data[: len(data) // 2]))  # damage, not a truncation, in a cut file too
    _refused_cheaply(path, f"HEADER record at byte 8 claims {claim} bytes")
    start, _ = _first_chunk(small_log)  # a chunk record
    data = bytearray(small_log.read_bytes())
    data[start + 1: start + 9] = struct.pack("<Q", claim)
    path.write_bytes(bytes(data))
    _refused_cheaply(path, f"CHUNK record at byte {start} claims {claim} bytes")


def test_a_chunk_claiming_a_huge_uncompressed_size_is_refused_before_allocating(small_log, tmp_path):
    chunk = _parsed_chunk(small_log)
    content = zstandard.ZstdDecompressor().decompress(chunk.data)
    # no content size in the zstd frame: zstandard would allocate the whole claim at once
    packed = zstandard.ZstdCompressor(write_content_size=False).compress(content)
    for claim in (2**31, 2**40, 2**64 - 1):
        bad = dataclasses.replace(chunk, data=packed, uncompressed_size=claim)
        _refused_cheaply(_spliced(small_log, tmp_path, record_bytes(bad)), f"claims {claim} bytes uncompressed")
    # the frame's own claim must agree with the chunk's (zstandard allocates the frame's)
    framed = zstandard.ZstdCompressor().compress(content + content)
    bad = dataclasses.replace(chunk, data=framed, uncompressed_size=len(content))
    _refused_cheaply(_spliced(small_log, tmp_path, record_bytes(bad)), f"frame claims {2 * len(content)} bytes")
    # an honest chunk without a content size in its frame reads back
    good = dataclasses.replace(chunk, data=packed)
    path = _spliced(small_log, tmp_path, record_bytes(good))
    assert len(log.read(path, check_crcs=False, allow_incomplete=True)) > 0


def test_lengths_inside_records_are_checked_against_the_record(small_log, tmp_path):
    start, length = _first_chunk(small_log)
    data = bytearray(small_log.read_bytes())
    # the chunk's compressed-data length: after start/end times, size, CRC and "zstd"
    at = start + 9 + 8 + 8 + 8 + 4 + 4 + 4
    assert struct.unpack_from("<Q", data, at)[0] == length - 9 - (at - start - 9) - 8
    data[at: at + 8] = struct.pack("<Q", 2**62)
    path = tmp_path / "inner.mcap"
    path.write_bytes(bytes(data))
    _refused_cheaply(path, "a Chunk record claims a 4611686018427387904-byte field")
    # a metadata record's name length (the ipmj.log record, before any chunk)
    data = bytearray(small_log.read_bytes())
    name = data.index(b"ipmj.log") - 4
    data[name: name + 4] = struct.pack("<I", 2**32 - 1)
    path.write_bytes(bytes(data))
    _refused_cheaply(path, "a Metadata record claims a 4294967295-byte field")


def test_a_record_inside_a_chunk_claiming_too_much_is_damage(small_log, tmp_path):
    chunk = _parsed_chunk(small_log)
    content = bytearray(zstandard.ZstdDecompressor().decompress(chunk.data))
    content[1:9] = struct.pack("<Q", 2**62)  # the first message record's length
    bad = dataclasses.replace(chunk, data=zstandard.ZstdCompressor().compress(bytes(content)),
                              uncompressed_crc=zlib.crc32(bytes(content)))
    _refused_cheaply(_spliced(small_log, tmp_path, record_bytes(bad)), "a record overruns the chunk")


def test_a_device_is_not_read(tmp_path):
    with pytest.raises(log.LogFormatError, match="not a regular file"):
        log.read("/dev/zero")
