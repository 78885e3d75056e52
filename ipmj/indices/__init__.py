"""The indices of a run: step, regulation and integral metrics, the settling band, and the
evaluation of a run against its task.

- ``metrics``, ``settling``, ``samples``: indices over sampled signals (numpy only).
- ``evaluation``: a ``Run`` scored against its task.

It may import ``ipmj.plant``, ``ipmj.controllers``, ``ipmj.problem`` and ``ipmj.loop`` (the
``Run`` record), and ``ipmj.settings`` (the settling band).
"""
