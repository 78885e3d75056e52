"""The native engine: compiled twins of ipmj's controllers run inside MuJoCo's callback.

- ``ipmj.loop.native.lower``: a controller object -> flat arrays (``supports``, ``lower``); no numba.
- ``ipmj.loop.native.laws``, ``ipmj.loop.native.fuzzy``: the compiled laws, operation for operation the
  Python classes' arithmetic (bit for bit).
- ``ipmj.loop.native.kernel``: the compiled control callback (the tick rules of ``ipmj.loop.simulation``).
- ``ipmj.loop.native.engine``: ``NativeLoop``, one run stepped in C.

``ipmj.loop.simulation.simulate(..., engine="native")`` (the default) uses it for every controller
``lower.supports``; numba is imported, and the callback compiled or loaded from its on-disk
cache, on the first native run of a process.
"""
