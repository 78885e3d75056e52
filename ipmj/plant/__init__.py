"""The plant: Table I's parameters, the equations of motion, the MJCF cart-pole, plant files,
sensors, disturbances, and a state written into a MuJoCo model.

- ``parameters``: ``CartPoleParams`` (SI units), ``TABLE_I``, the paper's variations.
- ``equations``: the Lagrange model (numpy), its linearisation and discretisation.
- ``mjcf``: ``CartPolePlant``, the MJCF model built from the parameters.
- ``files``: a plant file (JSON) read into parameters.
- ``sensors``, ``disturbances``: what the controller measures, and what is added to its force.
- ``poses``: a logged state written into ``qpos``/``qvel``.

The bottom layer: it may import ``ipmj.files`` and ``ipmj.settings`` only.
"""
