"""The paper's protocol: its Tables IV-XV as data, the runs they need, the report.

Modules: ``tables`` (definitions and the paper's values), ``runner`` (a process pool running
scenarios once each), ``analysis`` (cells, seed statistics, claim verdicts), ``figures``,
``report`` (REPORT.md, CSV, JSON), ``reproduce`` (the pipeline). Their command line
(``ipmj reproduce``, the ``experiments/table_NN.py`` scripts) is ``ipmj.cli.reproduce``.

It may import every package but ``ipmj.cli``: the capabilities (bounds, MPC, the trajectory
tracker, tuning) and everything below them.
"""
