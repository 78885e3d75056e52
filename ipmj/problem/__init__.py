"""The problem a run solves: tasks with their reference signals, and the test conditions.

- ``tasks``: ``Step``, ``Task``, the tasks by name, the swing-up.
- ``conditions``: nominal, input noise and the parameter variations.

It may import ``ipmj.plant``.
"""
