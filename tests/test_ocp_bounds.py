"""The stage bounds of the channel OCP (:mod:`auv_drake.control.tube.ocp.bounds`) on a hand-built
tightening: the rigid tube's box is the offline tightened one (eq. 14), not the original box."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from auv_drake.control.tube.ocp.bounds import NominalBox, RigidBounds, StartupBounds, startup_guard
from auv_drake.synthesis.results import Tightening, TubeTable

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


def _table(certified: bool) -> TubeTable:
    """A flexible tube whose stage-``k`` tightening is ``k`` hundredths on each state row."""
    rows = np.array([[0.01 * k, 0.01 * k, 0.0, 0.0] for k in range(HORIZON + 1)])
    return TubeTable(rho=0.5, c_w=0.1, c_delta_u=1.0, a=np.zeros(0), s=np.linspace(0.0, 0.9, HORIZON + 1),
                     row_coefficients=np.ones(4), row_tightening=rows, certified=certified)


def test_startup_guard_tightens_the_first_stage_by_one_flexible_step_only() -> None:
    lower, upper = startup_guard(TIGHTENING, _table(True), 2, HORIZON)
    np.testing.assert_allclose(upper[1], [0.09, 0.19])
    np.testing.assert_allclose(lower[1], [-0.09, -0.19])
    for stage in (0, 2, 3, 4):
        np.testing.assert_array_equal(upper[stage], [0.10, 0.20])
        np.testing.assert_array_equal(lower[stage], [-0.10, -0.20])
    # surge: the rigid box X ⊖ Ω at every stage
    lower, upper = startup_guard(TIGHTENING, _table(True), 2, HORIZON, first_stage_only=False)
    np.testing.assert_allclose(upper, np.tile([0.07, 0.16], (HORIZON + 1, 1)))
    np.testing.assert_allclose(lower, np.tile([-0.06, -0.15], (HORIZON + 1, 1)))
    # an uncertified table: the rigid box X ⊖ Ω at stage 1
    lower, upper = startup_guard(TIGHTENING, _table(False), 2, HORIZON)
    np.testing.assert_allclose(upper[1], [0.07, 0.16])
    np.testing.assert_allclose(lower[1], [-0.06, -0.15])


def test_guarded_startup_relaxes_a_row_the_measurement_leaves_at_stage_one() -> None:
    provider = StartupBounds(TIGHTENING, 2, HORIZON, startup_guard(TIGHTENING, _table(True), 2, HORIZON))
    inside = provider(0.0, np.array([0.0, 0.0]))
    np.testing.assert_allclose(inside.x_hi[1], [0.09, 0.19])
    between = provider(0.0, np.array([0.095, 0.0]))  # outside the stage-1 guard, inside X
    # the violated row: at least X's on every stage, with 5 % of the box width above the measurement
    np.testing.assert_allclose(between.x_hi[:, 0], np.full(HORIZON + 1, max(0.10, 0.095 + 0.05 * 0.20)))
    np.testing.assert_allclose(between.x_hi[1, 1], 0.19)
