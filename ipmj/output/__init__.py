"""Output for people and tools: rendered frames and videos, and the live Foxglove server.

- ``render``: offscreen frames and videos (OpenGL is loaded at the first frame).
- ``live``: a run served to Foxglove while it runs.

Beside it, ``ipmj.log`` writes and reads MCAP logs. It may import every layer up to
``ipmj.indices``, and ``ipmj.log``.
"""
