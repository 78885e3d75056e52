"""Plug-in controllers written only against ipmj's public API (``ipmj.gains.plugins``: the contract).

Run from the repository's root, where ``examples`` imports::

    ipmj run --controller examples.pole_placement:PolePlacement
    ipmj run --controller examples.sliding_mode:SlidingMode
    ipmj run --controller examples.policy:linear_policy
"""
