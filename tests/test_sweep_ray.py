"""The Ray backend (issue 13) on a local Ray instance: the same rows as the local pool, the same
results through ``map_batches`` and the reproduction's ``Executor``."""

from __future__ import annotations

import operator

import pytest
import ray  # the test extra installs it: CI runs these on a local instance

from ipmj.backends import map_batches, open_pool
from ipmj.experiments.runner import Executor
from ipmj.sweep import sweep

from test_sweep import grid_of, reference, rows_of  # noqa: F401  (the local table, computed once per module)


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_ray_gives_the_rows_of_the_local_pool(reference, tmp_path):  # noqa: F811
    result = sweep(grid_of(), tmp_path, jobs=2, backend="ray", progress=False)
    assert result["ran"] == 48 and rows_of(tmp_path / "results.csv") == rows_of(reference / "results.csv")
    assert (tmp_path / "SUMMARY.md").read_text().split("\nTask ")[1] == \
        (reference / "SUMMARY.md").read_text().split("\nTask ")[1]
    assert ray.is_initialized()  # a session the caller opened is left open


def test_map_batches_on_ray_hands_back_every_result_once():
    batches = [list(range(i, i + 3)) for i in range(0, 30, 3)]
    got = sorted(map_batches(sum, batches, backend="ray", jobs=2))
    assert got == sorted(sum(b) for b in batches) == sorted(map_batches(sum, batches, backend="local", jobs=1))
    with open_pool("ray", jobs=2) as pool:
        assert pool.workers == 2 and pool.capacity == 3


def test_the_reproduction_executor_runs_follow_ups_on_ray():
    seen = []

    def then(fn, r):
        seen.append(r)
        return [(abs, -r)] if r < 0 else []

    with Executor(2, backend="ray") as ex:
        ex.run_dynamic([(operator.neg, i) for i in range(1, 6)], then)
        assert sorted(ex.imap(abs, [-1, -2, 3])) == [1, 2, 3]
    assert sorted(seen) == [-5, -4, -3, -2, -1, 1, 2, 3, 4, 5]


def test_a_tune_on_ray_is_the_tune_on_the_local_pool():
    # The tuner's batches come back from Ray in completion order; the search must see them in
    # its own order (a mix-up would pair one candidate with another's cost).
    from ipmj.tuning import tune_one

    strip = lambda r: {k: v for k, v in r.items() if k not in ("wall_s", "workers", "backend")}  # noqa: E731
    local = tune_one("pid", "hanging", "position", evaluations=30, horizon=0.25, seed=3, jobs=2)
    on_ray = tune_one("pid", "hanging", "position", evaluations=30, horizon=0.25, seed=3, jobs=2, backend="ray")
    assert on_ray["backend"] == "ray" and strip(on_ray) == strip(local)
