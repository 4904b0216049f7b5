"""The stage bounds of the channel OCP (:mod:`auv_drake.control.ocp.bounds`) on a hand-built
tightening: the rigid tube's box is the offline tightened one (eq. 14), not the original box."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from auv_drake.control.ocp.bounds import NominalBox, RigidBounds
from auv_drake.synthesis.results import Tightening

HORIZON = 4
TIGHTENING = Tightening(state_lower=np.array([-0.10, -0.20]), state_upper=np.array([0.10, 0.20]),
                        state_lower_tightened=np.array([-0.06, -0.15]), state_upper_tightened=np.array([0.07, 0.16]),
                        input_max=0.4, input_max_tightened=0.3, rate_max=0.05, rate_max_tightened=0.02)


def test_rigid_bounds_without_a_nominal_box_are_the_tightened_box() -> None:
    bounds = RigidBounds(TIGHTENING, 2, HORIZON)()
    np.testing.assert_array_equal(bounds.x_lo, np.tile([-0.06, -0.15], (HORIZON + 1, 1)))
    np.testing.assert_array_equal(bounds.x_hi, np.tile([0.07, 0.16], (HORIZON + 1, 1)))
    np.testing.assert_array_equal(bounds.u_max, np.full(HORIZON, 0.3))
    np.testing.assert_array_equal(bounds.du_max, np.full(HORIZON, 0.02))
    np.testing.assert_array_equal(bounds.s, np.ones(HORIZON + 1))
    assert bounds.feasible


def test_rigid_bounds_intersect_a_nominal_box_that_is_tighter_in_one_row_only() -> None:
    box = NominalBox(np.array([-0.03, -1.0]), np.array([1.0, 1.0]), 1.0)
    bounds = RigidBounds(TIGHTENING, 2, HORIZON, box)()
    np.testing.assert_array_equal(bounds.x_lo[0], [-0.03, -0.15])
    np.testing.assert_array_equal(bounds.x_hi[0], [0.07, 0.16])
    np.testing.assert_array_equal(bounds.u_max, np.full(HORIZON, 0.3))


def test_nominal_box_of_a_tube_that_publishes_none_is_the_tightened_box() -> None:
    box = NominalBox.of(SimpleNamespace(tightening=TIGHTENING), 2)
    np.testing.assert_array_equal(box.lower, [-0.06, -0.15])
    np.testing.assert_array_equal(box.upper, [0.07, 0.16])
    assert box.input_max == 0.3
