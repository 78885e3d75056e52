"""The model check has limits (issue 40, finding 8): a log's model.xml that would make MuJoCo's
compile, its data or the renderer blow up is refused in one line, from its text, before
anything is compiled; ipmj's own model and a model just under the caps pass."""

from __future__ import annotations

import dataclasses
import time

import mujoco
import pytest

from ipmj import log
from ipmj.cli import main
from ipmj.log import model_guard
from ipmj.log.model_guard import (
    MAX_DOFS, MAX_ELEMENTS, MAX_MEMORY, MAX_REPLICATE, check_model_xml, parse_memory,
)
from ipmj.plant.parameters import TABLE_I
from ipmj.plant.mjcf import build_xml
from ipmj.runs.scenario import Scenario, run_scenario

ROOT = '<mujoco model="ipmj_cartpole_scene">'


def _with(extra: str, where: str = "<worldbody>", xml: str | None = None) -> str:
    """ipmj's model with ``extra`` right after ``where``."""
    xml = build_xml() if xml is None else xml
    head, sep, tail = xml.partition(where)
    assert sep, where
    return head + sep + extra + tail


MEMORY_BOMB = _with('<size memory="64G"/>', ROOT)
REPLICATE_BOMB = _with('<replicate count="1000" offset="0.01 0 0"><replicate count="1000" offset="0 0.01 0">'
                       '<replicate count="1000" offset="0 0 0.01"><geom class="visual" size="0.001"/>'
                       '</replicate></replicate></replicate>')  # 1e9 geoms


@pytest.fixture(autouse=True)
def no_compile(monkeypatch):
    """Nothing here may compile a model of these tests (one that replicates or sizes its
    memory): MuJoCo's compile of one raises, unless a test lets it (``allow_compile``);
    ipmj's own models (the log writer's fallback scene) still compile."""
    compile_xml = mujoco.MjModel.from_xml_string

    def guarded(xml, *args, **kwargs):
        if "<replicate" in xml or "<size" in xml:
            raise AssertionError("a crafted model was compiled")
        return compile_xml(xml, *args, **kwargs)

    monkeypatch.setattr(mujoco.MjModel, "from_xml_string", staticmethod(guarded))
    return monkeypatch


def allow_compile(monkeypatch):
    monkeypatch.undo()


@pytest.mark.parametrize("xml, names", [
    (MEMORY_BOMB, ["<size memory='64G'>", "68719476736 bytes", f"at most {MAX_MEMORY} bytes (64 MiB)"]),
    (REPLICATE_BOMB, ["<replicate count='1000'>", "makes 1000000 copies", f"at most {MAX_REPLICATE} in all"]),
], ids=["memory", "replicate"])
def test_the_two_bombs_are_refused_in_one_line_quickly(xml, names):
    start = time.perf_counter()
    with pytest.raises(log.UnsafeModelError) as err:
        check_model_xml(xml, source="run.mcap: model.xml")
    assert time.perf_counter() - start < 0.5
    message = str(err.value)
    assert "\n" not in message and message.startswith("run.mcap: model.xml: line ")
    for name in names:
        assert name in message


@pytest.fixture(scope="module")
def run():
    return run_scenario(Scenario(controller="lqr", task="position", configuration="hanging", duration=0.05))


@pytest.mark.parametrize("xml", [MEMORY_BOMB, REPLICATE_BOMB], ids=["memory", "replicate"])
def test_read_replay_and_video_refuse_the_bombs_without_compiling(xml, run, tmp_path, capsys):
    path = log.write(dataclasses.replace(run, model_xml_source=xml), tmp_path / "bomb.mcap")
    with pytest.raises(log.UnsafeModelError, match="bomb.mcap: model.xml: line"):
        log.read(path)
    for command in (["replay", str(path)], ["video", str(path), "-o", str(tmp_path / "x.mp4")]):
        assert main(command) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"ipmj {command[0]}: error:") and "refused" in err and "\n" not in err


UNDER_THE_CAPS = _with(
    f'<replicate count="10" offset="0 0.01 0"><replicate count="{MAX_REPLICATE // 10}" offset="0.01 0 0">'
    '<geom class="visual" size="0.001"/></replicate></replicate>'
    '<replicate count="9" offset="0.1 0 0"><body pos="0 1 0"><freejoint/>'
    '<inertial pos="0 0 0" mass="1" diaginertia="1e-3 1e-3 1e-3"/><geom class="visual" size="0.01"/></body>'
    '</replicate>',
    xml=_with('<size memory="64M" nuserdata="1000" nkey="10"/>', ROOT))


def test_a_model_just_under_the_caps_passes_and_compiles(no_compile):
    assert check_model_xml(UNDER_THE_CAPS) is UNDER_THE_CAPS
    allow_compile(no_compile)
    model = mujoco.MjModel.from_xml_string(UNDER_THE_CAPS)
    assert model.ngeom >= MAX_REPLICATE and model.nv == 2 + 9 * 6 <= MAX_DOFS
    assert model.narena == MAX_MEMORY


@pytest.mark.parametrize("scene", [True, False])
def test_ipmj_models_pass(scene):
    for params in (TABLE_I, TABLE_I.scaled(l=1.05, M=1.15)):
        xml = build_xml(params, scene=scene)
        assert check_model_xml(xml) is xml


def test_memory_syntax():
    assert parse_memory("-1") == -1
    assert parse_memory("4096") == 4096
    assert parse_memory("16M") == 16 << 20 and parse_memory("1k") == 1024 and parse_memory("2G") == 2 << 30
    assert parse_memory("1e3") is None and parse_memory("lots") is None and parse_memory("-2") is None
    check_model_xml(_with('<size memory="-1"/>', ROOT))
    check_model_xml(_with('<size memory="64M"/>', ROOT))
    with pytest.raises(log.UnsafeModelError, match="is not a size in bytes"):
        check_model_xml(_with('<size memory="1e3"/>', ROOT))
    with pytest.raises(log.UnsafeModelError, match="asks for 67109888 bytes"):
        check_model_xml(_with('<size memory="65537K"/>', ROOT))


# Other ways to make MuJoCo allocate or loop beyond reason, each refused with what it names.
OTHER_BOMBS = {
    "elements": (_with(f'<replicate count="{MAX_REPLICATE}"><geom size="0.1"/><geom size="0.1"/></replicate>'),
                 f"past {MAX_ELEMENTS}"),
    "degrees of freedom": (_with('<replicate count="20"><body><joint type="ball"/><geom size="0.1"/></body>'
                                 '</replicate>'), f"degrees of freedom (replication included) past {MAX_DOFS}"),
    "replicate count": (_with('<replicate count="0"><geom size="0.1"/></replicate>'), "not a positive integer"),
    "nesting": (_with("<body>" * 70 + "</body>" * 70), "nested 65 elements deep"),
    "skybox": (_with('<texture name="big" type="skybox" builtin="gradient" width="4096" height="4096"/>',
                     "<asset>"), "301989888 bytes (288 MiB)"),
    "texture width": (_with('<texture name="w" type="2d" builtin="checker" width="100000" height="1"/>',
                            "<asset>"), "<texture width='100000'> exceeds 4096"),
    "replicated textures": (_with('<replicate count="100"><texture type="2d" builtin="flat" width="1024" '
                                  'height="1024"/></replicate>', "<asset>"), "what the elements' sizes allocate"),
    "default texture": (_with('<default class="big"><texture width="4096"/></default>', "<default>"),
                        "in a default class sizes an allocation"),
    "height field": (_with('<hfield name="h" nrow="100000" ncol="100000" size="1 1 1 1"/>', "<asset>"),
                     "<hfield nrow='100000'> exceeds 4096"),
    "numeric": (_with('<numeric name="n" size="1000000000"/>', ROOT), "<numeric size='1000000000'> exceeds"),
    "nuserdata": (_with('<size nuserdata="1000000000"/>', ROOT), "<size nuserdata='1000000000'> exceeds 100000"),
    "nstack": (_with('<size nstack="1e12"/>', ROOT), "<size nstack='1e12'> exceeds"),
    "history": (_with('<motor joint="cart_slide" nsample="100000000"/>', "<actuator>"), "nsample='100000000'"),
    "iterations": (build_xml().replace('integrator="RK4"', 'integrator="RK4" iterations="1000000000"'),
                   "<option iterations='1000000000'> exceeds 1000"),
    "timestep": (build_xml().replace('timestep="0.001"', 'timestep="1e-12"'), "<option timestep='1e-12'> is below"),
    "offscreen": (build_xml().replace('offwidth="1280"', 'offwidth="100000"'), "<global offwidth='100000'> exceeds"),
    "shadow": (build_xml().replace('shadowsize="0"', 'shadowsize="1000000"'), "<quality shadowsize='1000000'>"),
    "not a number": (build_xml().replace('offwidth="1280"', 'offwidth="wide"'), "is not a list of finite numbers"),
    "text": (_with("<!--" + "x" * (1 << 20) + "-->", ROOT), "characters long"),
}


@pytest.mark.parametrize("case", sorted(OTHER_BOMBS))
def test_other_resource_bombs_are_refused(case):
    xml, names = OTHER_BOMBS[case]
    with pytest.raises(log.UnsafeModelError) as err:
        check_model_xml(xml)
    message = str(err.value)
    assert names in message and "refused" in message and "\n" not in message


def test_caps_are_documented():
    """The reliability page states every cap the guard enforces."""
    from pathlib import Path

    page = " ".join((Path(__file__).parents[1] / "docs" / "reliability.md").read_text().split())
    assert model_guard.MAX_XML_CHARS == 1 << 20 and model_guard.MAX_DEPTH == 64 and MAX_REPLICATE == 1000
    assert MAX_ELEMENTS == 2000 and MAX_DOFS == 60 and MAX_MEMORY == model_guard.MAX_DATA_BYTES == 64 << 20
    assert model_guard.MIN_TIMESTEP == 1e-5
    for text in ("1 MiB of text", "64 elements deep", "`<replicate count>` of 1000", "2000 elements",
                 "60 degrees of freedom", "`<size memory>` of 64 MiB", "at least 10 us"):
        assert text in page, text
