"""``python -m ipmj.trajectory``: plan the shipped plans (``ipmj.trajectory.plan.main``)."""

from ipmj.trajectory.plan import main

raise SystemExit(main())
