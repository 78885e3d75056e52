"""Controllers of the testbed: pure numpy objects implementing the Controller protocol (no mujoco import)."""
