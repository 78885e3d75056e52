"""Gains: the gain records of every family, the gain sets (paper, tuned, plug-in), building a
controller from them, and the plug-in contract.

- ``records``: the families' gain records and their checks.
- ``sets``: which gains a run gets (the paper's, the shipped tunes, a user's file).
- ``build``: ``build_controller``, where gain data meets the control laws.
- ``plugins``: the plug-in contract (entry points in ``ipmj.controllers``).

It may import ``ipmj.plant``, ``ipmj.paper``, ``ipmj.controllers`` and ``ipmj.problem``.
"""
