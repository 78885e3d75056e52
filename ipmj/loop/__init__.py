"""The closed loop: the engines that step a plant under a controller, and what a run records.

- ``simulation``: ``simulate`` (MuJoCo, Python or native engine) and ``simulate_analytic``.
- ``callbacks``: MuJoCo's process-wide control callback.
- ``recorder``: the Python engine's tick; ``record``: the ``Run`` record; ``stops``: why a
  run ends.
- ``native``: the compiled engine and the compiled twins of the controllers.

It may import ``ipmj.plant``, ``ipmj.paper``, ``ipmj.controllers`` and ``ipmj.problem``.
"""
