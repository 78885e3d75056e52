"""Your rig (issue 35): identify a real cart-pole from a recording, then run, tune and
reproduce on the identified plant.

- ``recording``: a rig's recording from a CSV or an ipmj log, checked;
- ``excitation``: a designed input to record with (a multisine within a force limit);
- ``model``: the rig model (the Lagrange cart-pole with viscous and dry friction), compiled;
- ``estimate``: equation error, output error, and their intervals and fit;
- ``plant_fit``: the fit refined on the MuJoCo plant itself;
- ``document``: the plant file ``ipmj identify`` writes, and its figure.

It may import the plant, the controllers, the problem, the loop and ``ipmj.log`` (a recording).
"""

from ipmj.identification.estimate import IdentificationError, Identified, identify
from ipmj.identification.recording import Recording, read_recording

__all__ = ["IdentificationError", "Identified", "identify", "Recording", "read_recording"]
