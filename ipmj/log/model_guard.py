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

The check has limits, so that no model can make the compile (or the renderer, or a replay's
stepping) blow up: a model is bounded by its text, before MuJoCo sees it. The caps (their
values: the constants below and docs/reliability.md; generous for a cart-pole of about 40
elements):

- ``MAX_XML_CHARS`` characters of text; elements nested at most ``MAX_DEPTH`` deep (a chain
  of bodies costs memory as its length squared).
- ``MAX_REPLICATE``: the product of nested ``<replicate count>``.
- ``MAX_ELEMENTS``: elements, counting each as many times as the replicates around it make
  it (and a ``<flexcomp>`` as its ``count`` points).
- ``MAX_DOFS``: degrees of freedom, replication included (a joint without its own ``type``
  counts as a free joint's six; a flex point as six too): MuJoCo sizes its arena, when
  ``<size memory>`` leaves it to guess, by the degrees of freedom and their constraints.
- ``MAX_MEMORY``: ``<size memory>`` (MuJoCo's syntax: an integer of bytes with an optional
  K, M, G, T, P or E suffix, powers of 1024: ``parse_memory``); ``-1`` (MuJoCo's guess) is
  allowed.
- ``MAX_DATA_BYTES``: what the elements' own sizes allocate, replication included (texture
  pixels, height-field samples, numeric arrays, sample histories); those sizes may not come
  from a default class.
- ``COUNT_LIMITS``: every attribute that sizes an allocation or a loop (``<size>``'s counts,
  textures, height fields, numeric arrays, sample histories, solver iterations, offscreen
  buffers...), each with its cap; ``MIN_TIMESTEP``: the smallest ``<option timestep>`` (a
  replay steps ``control_period / timestep`` times a tick).
"""

from __future__ import annotations

import math
import re
from xml.parsers import expat

from ipmj.log.errors import UnsafeModelError

__all__ = ["check_model_xml", "parse_memory", "MAX_XML_CHARS", "MAX_DEPTH", "MAX_REPLICATE", "MAX_ELEMENTS",
           "MAX_DOFS", "MAX_MEMORY", "MAX_DATA_BYTES", "COUNT_LIMITS", "MIN_TIMESTEP"]

#: The longest model text, characters (ipmj's model is about 3,000).
MAX_XML_CHARS = 1 << 20
#: The deepest nesting of elements (ipmj's model: 5).
MAX_DEPTH = 64
#: The largest product of nested ``<replicate count>``.
MAX_REPLICATE = 1000
#: The most elements a model may make, replication included (ipmj's model has about 40).
MAX_ELEMENTS = 2000
#: The most degrees of freedom a model may make, replication included (ipmj's model: 2).
MAX_DOFS = 60
#: The largest ``<size memory>``, bytes (64 MiB; a cart-pole's arena needs a few KiB).
MAX_MEMORY = 64 << 20
#: The most bytes the elements' own sizes may allocate, replication included (ipmj's
#: textures: about 1.4 MB).
MAX_DATA_BYTES = 64 << 20
#: The smallest ``<option timestep>``, s.
MIN_TIMESTEP = 1e-5
#: ``(element or None for any, attribute) -> (cap on each number of the value, cap on their
#: product or None)``: attributes that size an allocation or a loop. MuJoCo's defaults are
#: well below each cap.
COUNT_LIMITS: dict[tuple[str | None, str], tuple[float, float | None]] = {
    ("size", "nstack"): (MAX_MEMORY // 8, None),  # mjtNums
    ("size", "njmax"): (100_000, None),
    ("size", "nconmax"): (100_000, None),
    ("size", "nemax"): (100_000, None),
    ("size", "nuserdata"): (100_000, None),
    ("size", "nkey"): (1000, None),
    **{("size", f"nuser_{kind}"): (1000, None)
       for kind in ("body", "jnt", "geom", "site", "cam", "tendon", "actuator", "sensor")},
    ("texture", "width"): (4096, None),
    ("texture", "height"): (4096, None),
    ("texture", "nchannel"): (4, None),
    ("hfield", "nrow"): (4096, None),
    ("hfield", "ncol"): (4096, None),
    ("numeric", "size"): (100_000, None),
    (None, "nsample"): (10_000, None),  # an actuator's or a sensor's history
    ("option", "iterations"): (1000, None),
    ("option", "ls_iterations"): (1000, None),
    ("option", "noslip_iterations"): (1000, None),
    ("option", "ccd_iterations"): (1000, None),
    ("option", "sdf_iterations"): (1000, None),
    ("option", "sdf_initpoints"): (1000, None),
    ("lengthrange", "inttotal"): (100, None),  # s simulated per actuator while compiling
    ("texture", "gridsize"): (16, 16),
    ("mesh", "params"): (256, None),  # a built-in mesh's resolution (a sphere's subdivisions...)
    ("mesh", "maxhullvert"): (10_000, None),
    ("flexcomp", "count"): (MAX_ELEMENTS, MAX_ELEMENTS),
    ("flexcomp", "cellcount"): (MAX_ELEMENTS, MAX_ELEMENTS),
    ("flex", "cellcount"): (MAX_ELEMENTS, MAX_ELEMENTS),
    ("camera", "resolution"): (8192, None),
    ("contact", "num"): (100, None),  # the contact sensor's slots
    ("global", "offwidth"): (8192, None),
    ("global", "offheight"): (8192, None),
    ("global", "offsamples"): (16, None),
    ("quality", "shadowsize"): (8192, None),
    ("quality", "numslices"): (1000, None),
    ("quality", "numstacks"): (1000, None),
    ("quality", "numquads"): (1000, None),
}
#: The attributes of ``COUNT_LIMITS`` that size the data of ``MAX_DATA_BYTES``: given on the
#: element itself, never by a default class (which would make them every element's).
_DATA_SIZES = frozenset({("texture", "width"), ("texture", "height"), ("texture", "nchannel"), ("hfield", "nrow"),
                         ("hfield", "ncol"), ("numeric", "size"), (None, "nsample")})
#: Degrees of freedom of a joint by its ``type`` (none given: a default class may make it
#: anything, so a free joint's).
_JOINT_DOFS = {"hinge": 1, "slide": 1, "ball": 3, "free": 6}
_MEMORY = re.compile(r"\s*(\d+)\s*([KMGTPE]?)\s*", re.IGNORECASE)
_UNITS = {"": 0, "K": 1, "M": 2, "G": 3, "T": 4, "P": 5, "E": 6}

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


def parse_memory(value: str) -> int | None:
    """``<size memory>`` in bytes (MuJoCo's syntax: an integer with an optional K, M, G, T, P
    or E suffix, powers of 1024), -1 for ``-1`` (MuJoCo's guess), None if it is neither."""
    if value.strip() == "-1":
        return -1
    m = _MEMORY.fullmatch(value)
    return None if m is None else int(m.group(1)) << (10 * _UNITS[m.group(2).upper()])


def _numbers(value: str) -> list[float] | None:
    """The numbers of a whitespace-separated value, or None if one is not a number."""
    try:
        return [float(v) for v in value.split()]
    except ValueError:
        return None


def _bytes(n: float) -> str:
    return f"{n:.0f} bytes" if n < 1 << 20 else f"{n:.0f} bytes ({n / (1 << 20):.0f} MiB)"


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

    Also refused, before MuJoCo compiles anything: a model beyond the limits of the module
    docstring (its text, the product of nested ``<replicate>`` counts, the elements that
    replication makes, ``<size memory>``, every attribute of ``COUNT_LIMITS``, ``<option
    timestep>``). The message names the attribute, its value and what is allowed.

    Args:
        xml: the MJCF text.
        source: what to call it in the error (say ``"run.mcap: model.xml"``).

    Returns:
        ``xml`` unchanged.
    """
    if not isinstance(xml, str):
        raise UnsafeModelError(f"{source}: the model must be text, got {type(xml).__name__}")
    if len(xml) > MAX_XML_CHARS:
        raise UnsafeModelError(f"{source}: the model is {len(xml)} characters long; refused (at most "
                               f"{MAX_XML_CHARS}, 1 MiB, for a log's model)")
    parser = expat.ParserCreate()
    depth = [0]
    # The replication factor of each open element (the product of the replicate counts around
    # it and its own), whether it is in a default class, and the elements and bytes made so far.
    factors = [1]
    in_default = [False]
    in_world = [False]  # in <worldbody>: where a <joint> is a degree of freedom
    made = [0.0, 0.0, 0.0]  # elements, bytes, degrees of freedom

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
        if depth[0] > MAX_DEPTH:
            refuse(f"<{tag}> is nested {depth[0]} elements deep", f" (at most {MAX_DEPTH})")
        factor = factors[-1]
        made[0] += factor
        default = in_default[-1] or tag == "default"
        if tag == "replicate":
            count = _numbers(attributes.get("count", ""))
            if count is None or len(count) != 1 or not count[0] >= 1 or count[0] != int(count[0]):
                refuse(f"<replicate count={_show(attributes.get('count', ''))}> is not a positive integer", "")
            factor *= int(count[0])
            if factor > MAX_REPLICATE:
                refuse(f"<replicate count={_show(attributes['count'])}> makes {factor:.0f} copies, with the "
                       f"replicates around it", f" (at most {MAX_REPLICATE} in all)")
        if tag in ("flexcomp", "composite"):
            points = math.prod(max(1.0, c) for c in (_numbers(attributes.get("count", "")) or [10.0, 10.0, 10.0]))
            made[0] += factor * points
            made[2] += factor * points * 6
        elif tag in ("joint", "freejoint") and in_world[-1]:
            made[2] += factor * _JOINT_DOFS.get(attributes.get("type", "").strip() if tag == "joint" else "free", 6)
        if made[2] > MAX_DOFS:
            refuse(f"<{tag}> brings the degrees of freedom (replication included) past {MAX_DOFS}",
                   f" (at most {MAX_DOFS})")
        if made[0] > MAX_ELEMENTS:
            refuse(f"<{tag}> brings the elements the model makes (replication included) past {MAX_ELEMENTS}",
                   f" (at most {MAX_ELEMENTS})")
        made[1] += factor * _check_sizes(tag, attributes, default, refuse)
        if made[1] > MAX_DATA_BYTES:
            refuse(f"<{tag}> brings what the elements' sizes allocate (replication included) to {_bytes(made[1])}",
                   f" (at most {_bytes(MAX_DATA_BYTES)})")
        factors.append(factor)
        in_default.append(default)
        in_world.append(in_world[-1] or tag == "worldbody")

    def end(tag: str) -> None:
        factors.pop()
        in_default.pop()
        in_world.pop()
        depth[0] -= 1

    parser.StartDoctypeDeclHandler = doctype
    parser.EntityDeclHandler = entity
    parser.StartElementHandler = start
    parser.EndElementHandler = end
    try:
        parser.Parse(xml, True)
    except expat.ExpatError as exc:
        raise UnsafeModelError(f"{source}: not well-formed XML ({expat.ErrorString(exc.code)} at line "
                               f"{exc.lineno}, column {exc.offset}); refused") from None
    return xml


def _check_sizes(tag: str, attributes: dict[str, str], default: bool, refuse) -> float:
    """Refuse an attribute of ``<tag>`` beyond its cap (``COUNT_LIMITS``, ``MAX_MEMORY``,
    ``MIN_TIMESTEP``), or one of ``_DATA_SIZES`` in a default class; else the bytes that the
    element's own sizes allocate (``MAX_DATA_BYTES``)."""
    numbers: dict[str, list[float]] = {}
    for name, value in attributes.items():
        if tag == "size" and name == "memory":
            size = parse_memory(value)
            if size is None:
                refuse(f"<size memory={_show(value)}> is not a size in bytes", " (an integer with an optional K, M, "
                       "G, T, P or E suffix, or -1)")
            if size > MAX_MEMORY:
                refuse(f"<size memory={_show(value)}> asks for {_bytes(size)}",
                       f" (at most {_bytes(MAX_MEMORY)}, for a log's model)")
            continue
        if tag == "option" and name == "timestep":
            step = _numbers(value)
            if not step or not step[0] >= MIN_TIMESTEP:
                refuse(f"<option timestep={_show(value)}> is below {MIN_TIMESTEP:g} s", f" (at least {MIN_TIMESTEP:g} s)")
            continue
        key = (tag, name) if (tag, name) in COUNT_LIMITS else (None, name)
        cap = COUNT_LIMITS.get(key)
        if cap is None:
            continue
        if default and key in _DATA_SIZES:
            refuse(f"<{tag} {name}={_show(value)}> in a default class sizes an allocation",
                   f" (give {name} on each <{tag}> itself)")
        each, product = cap
        values = _numbers(value)
        if values is None or not all(math.isfinite(v) for v in values):
            refuse(f"<{tag} {name}={_show(value)}> is not a list of finite numbers", "")
        if max((abs(v) for v in values), default=0.0) > each:
            refuse(f"<{tag} {name}={_show(value)}> exceeds {each:g}", f" (at most {each:g} each, for a log's model)")
        if product is not None and math.prod(abs(v) for v in values) > product:
            refuse(f"<{tag} {name}={_show(value)}> makes more than {product:g}", f" (at most {product:g} in all)")
        numbers[name] = values

    def first(name: str, otherwise: float) -> float:
        return abs(numbers[name][0]) if numbers.get(name) else otherwise

    allocated = 8.0 * 16 * first("nsample", 0.0)  # (time, value) pairs of up to 8 numbers each
    if tag == "texture":
        width, height = first("width", 0.0), first("height", 0.0)
        if attributes.get("type", "").strip() in ("cube", "skybox"):  # six square faces
            width = height = max(width, height)
            height *= 6
        allocated += width * height * first("nchannel", 3.0)
    elif tag == "hfield":
        allocated += 4.0 * first("nrow", 0.0) * first("ncol", 0.0)
    elif tag == "numeric":
        allocated += 8.0 * first("size", 0.0)
    return allocated
