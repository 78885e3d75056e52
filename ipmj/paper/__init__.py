"""The paper: its printed model and numbers, section III's assessment, and its readings.

- ``printed``: the paper's equations (1)-(7) and its gains, as printed.
- ``assessment``: ranks, eigenvalues and the errata, computed against ``ipmj.plant``.
- ``readings``: where the paper's text allows more than one controller, each choice by name.

It may import ``ipmj.plant``.
"""
