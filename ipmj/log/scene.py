"""The run as Foxglove draws it: the ``/scene`` (``foxglove.SceneUpdate``) and ``/log``
(``foxglove.Log``) channels of a run log, in Foxglove's own schemas (``foxglove-schemas-protobuf``).

``/scene``: one entity ``cartpole`` in the frame ``world`` (the MJCF's world frame: x along
the rail, z up, the hinge at the origin when the cart is at x = 0) with

- ``rail``: a cube, the model's ``rail`` box;
- ``cart``: a cube, the model's ``cart_body`` box, centred at the logged ``x``;
- ``rod``: a cylinder, the model's ``rod`` capsule without its caps (diameter, length ``l``);
- ``bob``: a sphere, the model's ``bob``, at ``(x + l sin q, 0, l cos q)`` where ``q`` is the
  hinge angle from upright (``theta``, or ``theta + pi`` for a hanging run);
- the reference: a thin marker on the rail at the reference (m) for a position task, or an
  arrow on the cart of length 1 s times the reference (m/s) for a velocity task.

Every pose is MuJoCo's own: the logged state is written into the ``qpos`` of the model the run
simulated (its ``model.xml``, so a varied length is drawn at its length) by the same
``ipmj.plant.poses.Poser`` a video uses, and ``mj_kinematics`` places the geoms; sizes and colours are
the model's. A frame is drawn at the first tick at or after each multiple of ``1 / rate`` s
(``DEFAULT_SCENE_RATE``), at that tick's log time; a tick whose state is not finite (a diverged
run) is drawn at the last finite state.

``/log``: the run's start and its end (status, reason, time) as Foxglove log lines, beside the
JSON ``/status`` messages, so that Foxglove's Log panel lists them.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np
from google.protobuf import descriptor_pb2

__all__ = ["TOPIC_SCENE", "TOPIC_LOG", "DEFAULT_SCENE_RATE", "WORLD_FRAME", "ENTITY", "descriptor_set",
           "SceneDrawer", "frame_ticks", "log_line", "end_level", "scene_schema", "log_schema", "reference_output"]

TOPIC_SCENE = "/scene"
TOPIC_LOG = "/log"
#: Frames per simulated second on ``/scene``: smooth to the eye, and within 10% of a log's size.
DEFAULT_SCENE_RATE = 50.0
WORLD_FRAME = "world"
ENTITY = "cartpole"
#: Reference marker on the rail (a position task): full extents, m; colour RGBA.
MARKER_SIZE = (0.01, 0.14, 0.03)
MARKER_COLOR = (0.10, 0.65, 0.25, 1.0)
#: Arrow of a velocity reference: metres of shaft per m/s.
ARROW_SECONDS = 1.0


def descriptor_set(message_class: type) -> bytes:
    """The serialised ``FileDescriptorSet`` of a generated protobuf message class: its file and
    every file it imports, each after its imports (what MCAP's protobuf schema encoding holds)."""
    out = descriptor_pb2.FileDescriptorSet()
    seen: set[str] = set()

    def add(fd) -> None:
        if fd.name in seen:
            return
        seen.add(fd.name)
        for dep in fd.dependencies:
            add(dep)
        proto = descriptor_pb2.FileDescriptorProto()
        fd.CopyToProto(proto)
        out.file.append(proto)

    add(message_class.DESCRIPTOR.file)
    return out.SerializeToString()


@functools.cache
def scene_schema() -> tuple[str, bytes]:
    """``(name, FileDescriptorSet)`` of ``foxglove.SceneUpdate``."""
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    return SceneUpdate.DESCRIPTOR.full_name, descriptor_set(SceneUpdate)


@functools.cache
def log_schema() -> tuple[str, bytes]:
    """``(name, FileDescriptorSet)`` of ``foxglove.Log``."""
    from foxglove_schemas_protobuf.Log_pb2 import Log

    return Log.DESCRIPTOR.full_name, descriptor_set(Log)


def _stamp(msg, log_time: int) -> None:
    """A ``google.protobuf.Timestamp`` := ``log_time`` ns."""
    msg.seconds, msg.nanos = divmod(int(log_time), 1_000_000_000)


def _set_rgba(color, rgba) -> None:
    """A ``foxglove.Color`` := ``rgba`` (4 numbers in [0, 1])."""
    color.r, color.g, color.b, color.a = (float(v) for v in rgba)


def end_level(status: str) -> str:
    """The Foxglove log level of a run's end: INFO if it completed, WARNING if it fell, ERROR
    otherwise (diverged, error, incomplete)."""
    return "INFO" if status == "completed" else "WARNING" if status == "fell" else "ERROR"


def log_line(log_time: int, level: str, message: str) -> bytes:
    """A serialised ``foxglove.Log`` of ``level`` (``DEBUG``... ``FATAL``) at ``log_time`` ns, named ``ipmj``."""
    from foxglove_schemas_protobuf.Log_pb2 import Log

    msg = Log(level=Log.Level.Value(level), message=message, name="ipmj")
    _stamp(msg.timestamp, log_time)
    return msg.SerializeToString()


def reference_output(metadata: Mapping[str, Any]) -> str:
    """What a run's reference is, from its metadata's ``task.output``: ``position`` (m, the
    default) or ``velocity`` (m/s)."""
    task = metadata.get("task")
    if isinstance(task, Mapping) and task.get("output") in ("position", "velocity"):
        return str(task["output"])
    return "position"


_NAMES = {mujoco.mjtObj.mjOBJ_JOINT: ("cart_slide", "pole_hinge"),
          mujoco.mjtObj.mjOBJ_GEOM: ("rail", "cart_body", "rod", "bob")}


def _drawn_model(model_xml: str | None, metadata: Mapping[str, Any]) -> tuple[mujoco.MjModel, str]:
    """The model to draw on and where it came from: ``model_xml`` if it passes
    ``check_model_xml``, compiles and has models/cartpole.xml's named joints and geoms; else
    models/cartpole.xml built with ``metadata["params"]`` (or Table I's)."""
    from ipmj.log.errors import UnsafeModelError
    from ipmj.log.model_guard import check_model_xml

    why = "the run carries no model"
    if model_xml is not None:
        try:
            check_model_xml(model_xml)
            model = _compiled(model_xml)
            missing = [n for kind, names in _NAMES.items() for n in names if mujoco.mj_name2id(model, kind, n) < 0]
            if not missing:
                return model, "model.xml"
            why = f"model.xml lacks {', '.join(missing)}"
        except (UnsafeModelError, ValueError) as exc:
            why = f"model.xml refused: {exc}"
    from ipmj.plant.parameters import TABLE_I, CartPoleParams
    from ipmj.plant.mjcf import build_xml

    params = metadata.get("params")
    try:
        p = CartPoleParams.from_mapping(params) if isinstance(params, Mapping) else TABLE_I
    except (TypeError, ValueError):
        p = TABLE_I
    return _compiled(build_xml(p)), f"models/cartpole.xml with the run's parameters ({why})"


@functools.lru_cache(maxsize=16)
def _compiled(xml: str) -> mujoco.MjModel:
    """The model of ``xml``, compiled once per process rather than once per log: a
    reproduction's logs share a few; it is only read here."""
    return mujoco.MjModel.from_xml_string(xml)


class SceneDrawer:
    """``/scene`` frames of one run, drawn on the model it simulated.

    Args:
        model_xml: the MJCF simulated (the log's ``model.xml``); if None, unsafe, not
            compiling or not the cart-pole: models/cartpole.xml with the parameters of
            ``metadata["params"]``, or Table I's (``source`` says which).
        metadata: the run's metadata: ``configuration`` (default upright), ``task.output``
            (``position`` or ``velocity``: how the reference is drawn).
    """

    def __init__(self, model_xml: str | None, metadata: Mapping[str, Any]) -> None:
        from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

        from ipmj.plant.poses import Poser

        self.model, self.source = _drawn_model(model_xml, metadata)
        self.data = mujoco.MjData(self.model)
        self.poser = Poser(self.model, str(metadata.get("configuration") or "upright"))
        self.velocity_reference = reference_output(metadata) == "velocity"
        m = self.model
        self._geoms = {name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
                       for name in ("rail", "cart_body", "rod", "bob")}
        self._quat = np.empty(4)
        self._last_ok = [0.0, 0.0, 0.0, 0.0]
        mujoco.mj_kinematics(m, self.data)
        self._msg = SceneUpdate()
        e = self._msg.entities.add(frame_id=WORLD_FRAME, id=ENTITY, frame_locked=False)
        e.metadata.add(key="configuration", value=str(metadata.get("configuration") or "upright"))
        rail, cart = e.cubes.add(), e.cubes.add()
        self._box(rail, "rail")
        self._box(cart, "cart_body")
        rod = e.cylinders.add()
        r, half = m.geom_size[self._geoms["rod"]][:2]
        rod.size.x = rod.size.y = 2 * r
        rod.size.z = 2 * half
        rod.bottom_scale = rod.top_scale = 1.0
        self._color(rod.color, "rod")
        bob = e.spheres.add()
        bob.size.x = bob.size.y = bob.size.z = 2 * m.geom_size[self._geoms["bob"]][0]
        self._color(bob.color, "bob")
        self._positions = [(cart.pose.position, self._geoms["cart_body"]), (rod.pose.position, self._geoms["rod"]),
                           (bob.pose.position, self._geoms["bob"])]
        self._turning = [rod.pose.orientation, bob.pose.orientation]
        self._timestamp = e.timestamp
        if self.velocity_reference:
            marker = e.arrows.add(shaft_diameter=0.01, head_length=0.03, head_diameter=0.03)
            self._arrow_z = self._top("cart_body") + 0.03
        else:
            marker = e.cubes.add()
            marker.size.x, marker.size.y, marker.size.z = MARKER_SIZE
            marker.pose.position.z = self._top("rail") + MARKER_SIZE[2] / 2
            marker.pose.orientation.w = 1.0
        _set_rgba(marker.color, MARKER_COLOR)
        self._marker = marker

    def _top(self, geom: str) -> float:
        """Height of the top of a box geom at the state drawn, m."""
        g = self._geoms[geom]
        return float(self.data.geom_xpos[g][2] + self.model.geom_size[g][2])

    def _color(self, color, geom: str) -> None:
        m, g = self.model, self._geoms[geom]
        _set_rgba(color, m.mat_rgba[m.geom_matid[g]] if m.geom_matid[g] >= 0 else m.geom_rgba[g])

    def _box(self, cube, geom: str) -> None:
        g = self._geoms[geom]
        cube.size.x, cube.size.y, cube.size.z = (2 * float(v) for v in self.model.geom_size[g])
        self._color(cube.color, geom)
        self._place(cube.pose, g)

    def _place(self, pose, g: int) -> None:
        """``pose`` := the world pose of geom ``g`` (MuJoCo's quaternion is w, x, y, z)."""
        position, orientation = pose.position, pose.orientation
        position.x, position.y, position.z = self.data.geom_xpos[g].tolist()
        mujoco.mju_mat2Quat(self._quat, self.data.geom_xmat[g])
        orientation.w, orientation.x, orientation.y, orientation.z = self._quat.tolist()

    def frame(self, log_time: int, state: np.ndarray, reference: float) -> bytes:
        """The serialised ``SceneUpdate`` of one tick: ``state`` (4,) of the run's
        configuration, ``reference`` (m or m/s), at ``log_time`` ns."""
        values = [float(v) for v in state]
        if all(map(math.isfinite, values)):
            self._last_ok = values
        self.poser.set(self.data, self._last_ok, log_time * 1e-9)
        mujoco.mj_kinematics(self.model, self.data)
        xpos = self.data.geom_xpos
        for position, geom in self._positions:
            position.x, position.y, position.z = xpos[geom].tolist()
        # The cart only slides: its orientation stays the one drawn at the start.
        mujoco.mju_mat2Quat(self._quat, self.data.geom_xmat[self._geoms["rod"]])
        w, x, y, z = self._quat.tolist()
        for orientation in self._turning:
            orientation.w, orientation.x, orientation.y, orientation.z = w, x, y, z
        ref = float(reference) if math.isfinite(reference) else 0.0
        marker = self._marker
        if self.velocity_reference:
            cart = xpos[self._geoms["cart_body"]]
            marker.pose.position.x, marker.pose.position.z = float(cart[0]), self._arrow_z
            marker.pose.orientation.w, marker.pose.orientation.z = (1.0, 0.0) if ref >= 0 else (0.0, 1.0)
            marker.shaft_length = abs(ref) * ARROW_SECONDS
        else:
            marker.pose.position.x = ref
        _stamp(self._timestamp, log_time)
        return self._msg.SerializeToString()


def frame_ticks(time: np.ndarray, rate: float, last_frame: int) -> tuple[np.ndarray, int]:
    """Which of the ticks at ``time`` (m,) s are drawn: the first at or after each multiple of
    ``1 / rate`` s not drawn yet (``last_frame``: the number of the last frame drawn, -1 before
    the first). Returns the tick indices and the new ``last_frame``."""
    frames = np.floor(np.asarray(time) * rate + 1e-9).astype(np.int64)
    before = np.concatenate([[last_frame], frames[:-1]]) if len(frames) else frames
    picks = np.flatnonzero(frames > before)
    return picks, int(frames[-1]) if len(frames) else last_frame
