"""The outcome classes a test can reach on purpose: ``inserted`` (in the hole, not yet a success)."""

import numpy as np

from robosuite_peg.models.shapes import CLEARANCE_M


def test_inserted_outcome_inside_the_hole_short_of_success(lowdim_env):
    env = lowdim_env
    env.shape_choices = ["square"]
    try:
        # Start 10 mm inside the hole on its axis: deeper than inserted's 1 mm, short of success's 30 mm.
        env.set_next_start(offset=[0.0, 0.0, -0.010])
        env.reset()
        _, _, _, info = env.step(np.zeros(3))
        assert info["outcome"] == "inserted" and not info["is_success"], info
        assert 1.0 < info["insertion_depth_mm"] < 30.0
        assert info["lateral_error_mm"] < 1000 * CLEARANCE_M / 2
        # Lift the peg out: the episode's outcome is the best so far, so it stays "inserted".
        for _ in range(4):
            _, _, _, info = env.step(np.array([0.0, 0.0, 1.0]))
        assert info["insertion_depth_mm"] < -1.0 and info["outcome"] == "inserted"
        # The same start 5 mm above the entry is no insertion: a free-space step reads failure.
        env.set_next_start(offset=[0.0, 0.0, 0.005])
        env.reset()
        _, _, _, info = env.step(np.zeros(3))
        assert info["outcome"] == "failure" and info["insertion_depth_mm"] < 0
    finally:
        env.set_next_start(None)
