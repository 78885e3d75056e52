"""Runs: a run's identity (``Scenario``), running and replaying it, and the backends that run
many (a process pool, Ray).

- ``scenario``: ``Scenario``, ``run_scenario``, ``replay``.
- ``backends``: where a job's runs execute; a dead worker is reported, never waited for.

It may import every layer below it: the plant, the paper, the controllers, the problem, the
gains, the loop, the indices, and the output.
"""
