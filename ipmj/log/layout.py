"""A Foxglove layout for a run log: the 3D scene beside plots of the run's own signals.

``layout(path)`` reads a log's channels and the fields of their protobuf schemas (the
``FileDescriptorSet`` each schema holds, as Foxglove reads it) and returns a layout (the JSON
that Foxglove's "Import layout" takes): a 3D panel on ``/scene`` following the ``world`` frame;
plots of the pendulum angle (and what the sensors measured, if logged), of the cart position
with its reference (the cart velocity for a velocity task), of the force commanded and applied,
and of each of the controller's internal signals; and a Log panel on ``/log``. Every message
path is built from a channel of that log and a field of its schema, so none is dangling.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from typing import Any

from ipmj.log.errors import LogCorruptError, LogFormatError
from ipmj.log.scene import TOPIC_LOG, TOPIC_SCENE, WORLD_FRAME, reference_output
from ipmj.log.schemas import TOPIC_CONTROL, TOPIC_INTERNALS, TOPIC_MEASURED_STATE, TOPIC_STATE

__all__ = ["layout", "channel_fields", "message_paths", "write_layout"]


def channel_fields(path: str | os.PathLike) -> tuple[dict[str, tuple[str, tuple[str, ...]]], dict[str, dict[str, str]]]:
    """``({topic: (schema name, field names)}, metadata records)`` of the log at ``path``: the
    top-level fields of each protobuf channel's message, from the schema in the file (its
    summary alone is read, with the ``mcap`` library); ``LogCorruptError`` for a schema that is
    not a descriptor set defining its message."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    if summary is None:
        raise LogFormatError(f"{path}: the log has no summary (an unfinished log)")
    out: dict[str, tuple[str, tuple[str, ...]]] = {}
    for ch in summary.channels.values():
        schema = summary.schemas.get(ch.schema_id)
        fields: tuple[str, ...] = ()
        if schema is not None and schema.encoding == "protobuf":
            try:
                pool = descriptor_pool.DescriptorPool()
                for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                    pool.Add(fd)
                fields = tuple(f.name for f in pool.FindMessageTypeByName(schema.name).fields)
            except (message.DecodeError, TypeError, KeyError, ValueError) as exc:
                why = (str(exc).strip().splitlines() or [""])[0]
                raise LogCorruptError(f"{path}: the schema {schema.name!r} of channel {ch.topic} is not a protobuf "
                                      f"descriptor set defining it ({type(exc).__name__}: {why}): the file is "
                                      "damaged") from None
        out[ch.topic] = (schema.name if schema else "", fields)
    return out, metadata


def _plot(title: str, series: Sequence[tuple[str, str]]) -> dict[str, Any]:
    return {"foxglovePanelTitle": title, "paths": [
        {"value": value, "label": label, "enabled": True, "timestampMethod": "receiveTime"} for value, label in series],
        "showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True, "legendDisplay": "floating",
        "showPlotValuesInLegend": True, "isSynced": True, "xAxisVal": "timestamp", "sidebarDimension": 240}


def _split(ids: Sequence[str], direction: str) -> Any:
    """Panels ``ids`` in equal shares along ``direction`` (a binary tree of splits)."""
    if len(ids) == 1:
        return ids[0]
    half = len(ids) // 2
    return {"first": _split(ids[:half], direction), "second": _split(ids[half:], direction),
            "direction": direction, "splitPercentage": round(100 * half / len(ids), 3)}


def _task_output(metadata: Mapping[str, Mapping[str, str]]) -> str:
    """The reference's kind (``scene.reference_output``) of a log's ``ipmj.loop.record`` metadata record."""
    try:
        task = json.loads(metadata["ipmj.loop.record"]["task"])
    except (KeyError, TypeError, ValueError):
        task = None
    return reference_output({"task": task})


def layout(path: str | os.PathLike) -> dict[str, Any]:
    """The Foxglove layout (module docstring) for the log at ``path``."""
    channels, metadata = channel_fields(path)

    def series(topic: str, *wanted: tuple[str, str]) -> list[tuple[str, str]]:
        fields = channels.get(topic, ("", ()))[1]
        return [(f"{topic}.{field}", label) for field, label in wanted if field in fields]

    velocity = _task_output(metadata) == "velocity"
    reference = series(TOPIC_CONTROL, ("reference", "reference"))
    cart = [("Cart velocity (m/s) and reference" if velocity else "Cart position (m) and reference",
             series(TOPIC_STATE, ("x_dot", "x_dot") if velocity else ("x", "x")) + reference)]
    plots = [
        ("Pendulum angle (rad)", series(TOPIC_STATE, ("theta", "theta")) +
         series(TOPIC_MEASURED_STATE, ("theta", "theta measured"))),
        *cart,
        ("Force (N)", series(TOPIC_CONTROL, ("force_commanded", "commanded"), ("force_applied", "applied"),
                             ("disturbance", "disturbance"))),
    ]
    internals = channels.get(TOPIC_INTERNALS, ("", ()))[1]
    if internals:
        plots.append(("Controller internals", series(TOPIC_INTERNALS, *((f, f) for f in internals))))
    config: dict[str, Any] = {}
    plot_ids = []
    for i, (title, paths) in enumerate(plots):
        if paths:
            plot_ids.append(f"Plot!ipmj{i}")
            config[plot_ids[-1]] = _plot(title, paths)
    left = []
    if TOPIC_SCENE in channels:
        config["3D!ipmj"] = {
            "foxglovePanelTitle": "Cart-pole", "followMode": "follow-none", "followTf": WORLD_FRAME,
            "cameraState": {"distance": 2.2, "perspective": True, "phi": 80, "thetaOffset": 0, "fovy": 45,
                            "target": [0, 0, 0], "targetOffset": [0, 0, 0], "targetOrientation": [0, 0, 0, 1],
                            "near": 0.01, "far": 100},
            "scene": {}, "transforms": {}, "topics": {TOPIC_SCENE: {"visible": True}},
            "layers": {"grid": {"layerId": "foxglove.Grid", "visible": True, "frameLocked": True, "frameId": WORLD_FRAME,
                                "size": 4, "divisions": 40, "lineWidth": 1, "color": "#248eff40",
                                "position": [0, 0, -0.5], "rotation": [0, 0, 0]}},
        }
        left.append("3D!ipmj")
    if TOPIC_LOG in channels:
        config["RosOut!ipmj"] = {"foxglovePanelTitle": "Run log", "topicToRender": TOPIC_LOG,
                                 "minLogLevel": 1, "searchTerms": []}
        left.append("RosOut!ipmj")
    tree: Any = None
    if left:
        tree = left[0] if len(left) == 1 else {"first": left[0], "second": left[1], "direction": "column",
                                               "splitPercentage": 75}
    if plot_ids:
        plots_tree = _split(plot_ids, "column")
        tree = plots_tree if tree is None else {"first": tree, "second": plots_tree, "direction": "row",
                                                "splitPercentage": 45}
    return {"configById": config, "globalVariables": {}, "userNodes": {}, "linkedGlobalVariables": [],
            "playbackConfig": {"speed": 1}, "layout": tree}


def message_paths(layout_: Mapping[str, Any]) -> list[str]:
    """Every topic or message path a layout names: plot paths, 3D topics, the Log panel's topic."""
    out: list[str] = []
    for panel in layout_["configById"].values():
        out += [p["value"] for p in panel.get("paths", [])]
        out += list(panel.get("topics", {}))
        if "topicToRender" in panel:
            out.append(panel["topicToRender"])
    return out


def write_layout(log_path: str | os.PathLike, out: str | os.PathLike) -> dict[str, Any]:
    """Write the layout of ``log_path`` to ``out`` (JSON, written whole); returns it."""
    from ipmj.files import write_text

    lay = layout(log_path)
    write_text(out, json.dumps(lay, indent=2) + "\n")
    return lay
