"""Linear model predictive control of the cart-pole (issue 34): the condensed QP
(``formulation``), its exact box-QP solver (``box_qp``), the compiled tick (``step``) and the
layouts they share (``layout``). The controller is ``ipmj.mpc.controller.MPCController``.

It may import the plant, the controllers, the gains (the plug-in contract) and the loop
(``ipmj.loop.native.compiling``, for its compiled step).
"""

from ipmj.mpc.formulation import MPCDesign, design_mpc

__all__ = ["MPCDesign", "design_mpc"]
