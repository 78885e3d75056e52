"""``check_model_xml``: the MJCF attached to a log is untrusted input; refuse one that reaches
outside itself before MuJoCo compiles it.

A log's ``model.xml`` is what ``replay`` and ``video`` compile. MuJoCo resolves ``<include
file>``, asset files (meshes, textures, height fields, skins, models), asset folders and
plugins from the file system and loads plugin libraries, so a crafted log could make it read
any file the user can read, or load native code. ipmj's own model is self-contained (built-in
textures, primitive geoms), so any of these means the log was not written by ipmj.

Parsed with Python's expat (what ``xml.etree`` uses): a DOCTYPE, and with it every entity
declaration (the entity-expansion risk: ``defusedxml`` is not a dependency), is refused
before any entity is declared, and an undefined entity reference is a parse error.
"""

from __future__ import annotations

import re
from xml.parsers import expat

from ipmj.log.errors import UnsafeModelError

__all__ = ["check_model_xml"]

#: Elements refused wherever they appear, and why.
REFUSED_ELEMENTS = {
    "include": "includes another file",
    "extension": "loads an engine plugin",
    "plugin": "uses an engine plugin",
    "instance": "configures an engine plugin",
}
#: Attributes that name a file or a folder (besides every ``file*`` attribute: ``file``,
#: ``fileright``, ``fileleft``... of a cube texture), or a plugin.
REFUSED_ATTRIBUTES = frozenset({"filename", "meshdir", "texturedir", "assetdir", "content_type", "plugin"})

# A value that looks like a path outside the model: a parent-folder step, an absolute or
# home-relative path, a URI or a drive letter. A lone "/" is allowed: it is the name of the
# root default class that dm_control writes (class="/").
_PATH_LIKE = re.compile(r"(^|[\\/])\.\.([\\/]|$)|^[\\/].|^~|^[A-Za-z][A-Za-z0-9+.\-]*:[\\/]")


def _refused_attribute(name: str) -> bool:
    n = name.lower()
    return n.startswith("file") or n in REFUSED_ATTRIBUTES


def _show(value: str) -> str:
    # repr: one line whatever the value holds; cut: a crafted value may be long
    return repr(value if len(value) <= 60 else value[:57] + "...")


def check_model_xml(xml: str, *, source: str = "model.xml") -> str:
    """``xml`` if it is a self-contained MJCF document; else ``UnsafeModelError``.

    Refused (the one-line message names ``source``, the line, the element and the attribute):
    a DOCTYPE or entity declaration; XML that does not parse; a root other than ``<mujoco>``;
    any ``<include>``, ``<extension>``, ``<plugin>`` or ``<instance>`` element; any attribute
    naming a file, folder or plugin (``file``, ``file*``, ``filename``, ``meshdir``,
    ``texturedir``, ``assetdir``, ``content_type``, ``plugin``); any attribute value that looks
    like a path outside the model (``..`` steps, absolute paths, ``~``, URIs, drive letters).

    Args:
        xml: the MJCF text.
        source: what to call it in the error (say ``"run.mcap: model.xml"``).

    Returns:
        ``xml`` unchanged.
    """
    if not isinstance(xml, str):
        raise UnsafeModelError(f"{source}: the model must be text, got {type(xml).__name__}")
    parser = expat.ParserCreate()
    depth = [0]

    def refuse(what: str, why: str = " (a log's model must be self-contained)") -> None:
        raise UnsafeModelError(f"{source}: line {parser.CurrentLineNumber}: {what}; refused{why}")

    def doctype(name, *_args) -> None:
        refuse(f"a DOCTYPE declaration (<!DOCTYPE {name}>; entities are refused)")

    def entity(name, *_args) -> None:
        refuse(f"an entity declaration ({name!r})")

    def start(tag: str, attributes: dict[str, str]) -> None:
        if depth[0] == 0 and tag != "mujoco":
            refuse(f"the root element is <{tag}>, not <mujoco>", "")
        depth[0] += 1
        why = REFUSED_ELEMENTS.get(tag.lower())
        if why is not None:
            refuse(f"<{tag}> {why}")
        for name, value in attributes.items():
            if _refused_attribute(name):
                refuse(f"<{tag} {name}={_show(value)}> names a file, folder or plugin")
            if _PATH_LIKE.search(value):
                refuse(f"<{tag} {name}={_show(value)}> looks like a path outside the model")

    parser.StartDoctypeDeclHandler = doctype
    parser.EntityDeclHandler = entity
    parser.StartElementHandler = start
    try:
        parser.Parse(xml, True)
    except expat.ExpatError as exc:
        raise UnsafeModelError(f"{source}: not well-formed XML ({expat.ErrorString(exc.code)} at line "
                               f"{exc.lineno}, column {exc.offset}); refused") from None
    return xml
