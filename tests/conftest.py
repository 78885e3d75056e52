"""Shared fixtures. MUJOCO_GL is set by ipmj itself before mujoco is imported."""

import numpy as np
import pytest

import ipmj  # noqa: F401


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def _unresolved_paths(layout: dict, log_path) -> list[str]:
    """The topics and message paths of a Foxglove ``layout`` that do not resolve in the log at
    ``log_path``: read with the ``mcap`` library and Google's protobuf runtime from the schemas
    in the file (independently of ipmj.log), a path ``/topic.field`` must name a channel of the
    log and a field of its message."""
    from google.protobuf import descriptor_pb2, descriptor_pool
    from mcap.reader import make_reader

    with open(log_path, "rb") as f:
        summary = make_reader(f).get_summary()
    fields: dict[str, set[str]] = {}
    for ch in summary.channels.values():
        schema = summary.schemas[ch.schema_id]
        names: set[str] = set()
        if schema.encoding == "protobuf":
            pool = descriptor_pool.DescriptorPool()
            for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                pool.Add(fd)
            names = {f.name for f in pool.FindMessageTypeByName(schema.name).fields}
        fields[ch.topic] = names
    bad = []
    for panel in layout["configById"].values():
        for topic in list(panel.get("topics", {})) + ([panel["topicToRender"]] if "topicToRender" in panel else []):
            if topic not in fields:
                bad.append(topic)
        for p in panel.get("paths", []):
            topic = max((t for t in fields if p["value"].startswith(t + ".")), key=len, default=None)
            if topic is None or p["value"][len(topic) + 1:] not in fields[topic]:
                bad.append(p["value"])
    return bad


@pytest.fixture
def unresolved_paths():
    return _unresolved_paths


#: The suite's heaviest files, heaviest first (seconds of one worker, measured on 2 cores: 92,
#: 88, 74, 54, 53, 47, 37, 29). With ``--dist loadfile`` a file runs whole on one worker, and the
#: workers take files in collection order: a heavy file taken last keeps one worker busy while
#: the other idles. Collected first, they are spread across the workers from the start.
HEAVY_FIRST = ("test_cli_faults.py", "test_benchmarks.py", "test_identification.py", "test_examples.py",
               "test_experiments.py", "test_tuning.py", "test_no_gl.py", "test_bounds.py")


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: each file keeps its order
