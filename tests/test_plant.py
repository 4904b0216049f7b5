"""Tests of ``auv_drake.systems.plant`` through Drake diagrams (model: ``docs/design.md`` §2)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource, MatrixGain, VectorLogSink
from scipy.spatial.transform import Rotation

from auv_drake.model.dynamics import STATE_SIZE
from auv_drake.model.vehicle import VehicleParameters
from auv_drake.systems.plant import AuvPlant


def _plant_diagram(vehicle, delta_cd, actuation, initial_state, fin_feedback=None, log_period=0.5):
    """Plant with constant actuation (plus optional linear fin feedback on the state) and a state logger."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(AuvPlant(vehicle, delta_cd, np.array([15.0, 0.35, 0.25]), initial_state))
    constant = builder.AddSystem(ConstantVectorSource(np.asarray(actuation, float)))
    if fin_feedback is None:
        builder.Connect(constant.get_output_port(), plant.GetInputPort("actuation"))
    else:
        gain = builder.AddSystem(MatrixGain(fin_feedback))
        adder = builder.AddSystem(Adder(2, 3))
        builder.Connect(plant.GetOutputPort("state"), gain.get_input_port())
        builder.Connect(constant.get_output_port(), adder.get_input_port(0))
        builder.Connect(gain.get_output_port(), adder.get_input_port(1))
        builder.Connect(adder.get_output_port(), plant.GetInputPort("actuation"))
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(5)))
    builder.Connect(zero.get_output_port(), plant.GetInputPort("disturbance"))
    logger = builder.AddSystem(VectorLogSink(10, log_period))
    builder.Connect(plant.GetOutputPort("state"), logger.get_input_port())
    return builder.Build(), plant, logger


def _run(diagram, logger, duration):
    simulator = Simulator(diagram)
    simulator.get_mutable_integrator().set_target_accuracy(1e-9)
    simulator.AdvanceTo(duration)
    log = logger.FindLog(simulator.get_context())
    return log.sample_times(), log.data().T


@pytest.mark.parametrize("delta_cd", [-0.2, 0.0, 0.2])
@pytest.mark.slow
def test_constant_thrust_reaches_drag_balance_speed(vehicle: VehicleParameters, delta_cd: float) -> None:
    """Constant F_x → u_ss = sqrt(F_x / (−X_uu (1 + δ_CD))) within 1 %.

    Fins hold the vehicle level (a PD law on θ and q, zero at the steady state, so the steady
    balance is the open-loop one): without it the pitch plane, unstable at cruise, diverges.
    """
    surge_force = 5.0
    feedback = np.zeros((3, 10))
    feedback[2, 3], feedback[2, 8] = 0.5, 1.0  # δ_s = 0.5 θ + 1.0 q
    initial = np.zeros(STATE_SIZE)
    initial[5] = 0.1
    diagram, _, logger = _plant_diagram(vehicle, delta_cd, [surge_force, 0, 0], initial, feedback)
    _, states = _run(diagram, logger, 120.0)
    expected = np.sqrt(surge_force / (-vehicle.X_uu * (1.0 + delta_cd)))
    assert states[-1, 5] == pytest.approx(expected, rel=0.01)
    assert abs(states[-1, 5] - states[-10, 5]) < 1e-3 * expected  # it has settled


@pytest.mark.parametrize("pitch_deg, yaw_deg", [(0.0, 0.0), (-8.0, 27.0), (12.0, -135.0), (5.0, 170.0)])
def test_straight_run_moves_along_rotated_body_axis(
    vehicle: VehicleParameters, pitch_deg: float, yaw_deg: float
) -> None:
    """With z_g = 0 and neutral buoyancy a pure surge is an equilibrium: the pose must move along
    the body x-axis rotated by R = Rz(ψ) Ry(θ), computed here with scipy's rotations."""
    level = vehicle.replace(z_g=0.0)
    speed = 1.3
    start = np.array([2.0, -1.0, 4.0, np.deg2rad(pitch_deg), np.deg2rad(yaw_deg)])
    initial = np.concatenate([start, [speed, 0, 0, 0, 0]])
    drag_force = -level.X_uu * speed * speed
    diagram, _, logger = _plant_diagram(level, 0.0, [drag_force, 0, 0], initial)
    times, states = _run(diagram, logger, 10.0)
    rotation = Rotation.from_euler("ZYX", [yaw_deg, pitch_deg, 0.0], degrees=True).as_matrix()
    expected = start[:3] + np.outer(times, speed * rotation[:, 0])
    np.testing.assert_allclose(states[:, :3], expected, atol=1e-6)
    np.testing.assert_allclose(states[:, 3:5], np.tile(start[3:], (len(times), 1)), atol=1e-9)


def _analytic_linearisation(p: VehicleParameters, u: float) -> tuple[np.ndarray, np.ndarray]:
    """A, B of the model (eqs. 17–18, ``docs/design.md`` §2) at (η = 0, ν = (u, 0, 0, 0, 0)), derived by hand."""
    m, zg = p.mass, p.z_g
    mass = np.array(
        [
            [m - p.X_udot, 0, 0, m * zg, 0],
            [0, m - p.Y_vdot, 0, 0, -p.Y_rdot],
            [0, 0, m - p.Z_wdot, -p.Z_qdot, 0],
            [m * zg, 0, -p.M_wdot, p.Iyy - p.M_qdot, 0],
            [0, -p.N_vdot, 0, 0, p.Izz - p.N_rdot],
        ]
    )
    # ∂(h + f_hs)/∂(η, ν): columns (x, y, z, θ, ψ, u, v, w, q, r)
    forces = np.zeros((5, 10))
    forces[0, 5] = 2 * p.X_uu * u
    forces[1, 6], forces[1, 9] = p.Y_uv * u, (p.Y_ur - m) * u
    forces[2, 7], forces[2, 8] = p.Z_uw * u, (p.Z_uq + m) * u
    forces[3, 7], forces[3, 8] = p.M_uw * u, p.M_uq * u
    forces[4, 6], forces[4, 9] = p.N_uv * u, p.N_ur * u
    forces[0, 3] = -(p.weight - p.buoyancy)
    forces[3, 3] = -zg * p.weight
    kinematics = np.zeros((5, 10))
    kinematics[0, 5] = 1.0
    kinematics[1, 4], kinematics[1, 6] = u, 1.0
    kinematics[2, 3], kinematics[2, 7] = -u, 1.0
    kinematics[3, 8] = 1.0
    kinematics[4, 9] = 1.0
    inputs = np.zeros((5, 3))
    inputs[0, 0] = 1.0
    inputs[1, 1], inputs[4, 1] = p.Y_uudr * u * u, p.N_uudr * u * u
    inputs[2, 2], inputs[3, 2] = p.Z_uuds * u * u, p.M_uuds * u * u
    a = np.vstack([kinematics, np.linalg.solve(mass, forces)])
    b = np.vstack([np.zeros((5, 3)), np.linalg.solve(mass, inputs)])
    return a, b


def test_linearisation_at_cruise_matches_analytic_model(vehicle: VehicleParameters) -> None:
    """Numerical Jacobian of the diagram's derivatives at steady u = 1 m/s vs the model by hand."""
    u = 1.0
    trim_force = -vehicle.X_uu * u * u
    builder = DiagramBuilder()
    plant = builder.AddSystem(AuvPlant(vehicle, 0.0, np.array([15.0, 0.35, 0.25])))
    builder.ExportInput(plant.GetInputPort("actuation"), "actuation")
    builder.ExportInput(plant.GetInputPort("disturbance"), "disturbance")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    trim_state = np.zeros(STATE_SIZE)
    trim_state[5] = u
    trim_input = np.array([trim_force, 0.0, 0.0])
    diagram.get_input_port(1).FixValue(context, np.zeros(5))

    def derivatives(state: np.ndarray, actuation: np.ndarray) -> np.ndarray:
        context.SetContinuousState(state)
        diagram.get_input_port(0).FixValue(context, actuation)
        return diagram.EvalTimeDerivatives(context).CopyToVector()

    np.testing.assert_allclose(
        derivatives(trim_state, trim_input), [u, 0, 0, 0, 0, 0, 0, 0, 0, 0], atol=1e-12
    )
    step = 1e-8  # the |w|w-type terms make a central difference O(step) off: keep it small
    a_num = np.column_stack(
        [
            (derivatives(trim_state + step * e, trim_input) - derivatives(trim_state - step * e, trim_input))
            / (2 * step)
            for e in np.eye(10)
        ]
    )
    b_num = np.column_stack(
        [
            (derivatives(trim_state, trim_input + step * e) - derivatives(trim_state, trim_input - step * e))
            / (2 * step)
            for e in np.eye(3)
        ]
    )
    a_ref, b_ref = _analytic_linearisation(vehicle, u)
    np.testing.assert_allclose(a_num, a_ref, atol=1e-6)
    np.testing.assert_allclose(b_num, b_ref, atol=1e-6)



def _lateral_poles(p: VehicleParameters, u: float) -> np.ndarray:
    """Poles of the linearised (v, r) dynamics at surge speed ``u``, from the coefficients alone.

    ``M_y (v̇, ṙ) = u [[Y_uv, Y_ur − m], [N_uv, N_ur]] (v, r)`` (the heading model of eqs. 20–21,
    corrected): with ``A = M_y⁻¹ L`` the poles are ``tr/2 ± sqrt(tr²/4 − det)``, written out with
    ``det(M_y⁻¹ L) = det L / det M_y`` so that no matrix inverse or eigen-solver is involved.
    """
    m = p.mass
    m11, m12, m21, m22 = m - p.Y_vdot, -p.Y_rdot, -p.N_vdot, p.Izz - p.N_rdot
    l11, l12, l21, l22 = p.Y_uv * u, (p.Y_ur - m) * u, p.N_uv * u, p.N_ur * u
    det_m = m11 * m22 - m12 * m21
    trace = (m22 * l11 - m12 * l21 + m11 * l22 - m21 * l12) / det_m  # tr(adj(M) L) / det M
    det = (l11 * l22 - l12 * l21) / det_m
    root = np.sqrt(complex(trace * trace / 4 - det))
    return np.sort_complex(np.array([trace / 2 - root, trace / 2 + root]))


def _vertical_poles(p: VehicleParameters, u: float) -> np.ndarray:
    """Poles of the linearised (w, q, θ) dynamics at surge speed ``u`` with u held, from the coefficients.

    Heave and pitch forces ``Z_uw u w + (Z_uq + m) u q``, ``M_uw u w + M_uq u q − z_g W θ``, the surge
    row's ``−(W − B) θ``, through the (u, w, q) block of the inertia matrix (the surge–pitch coupling
    ``m z_g`` included), and ``θ̇ = q``; the characteristic polynomial is solved by ``np.roots``.
    """
    m, zg = p.mass, p.z_g
    inertia = np.array(  # rows and columns (u, w, q)
        [[m - p.X_udot, 0.0, m * zg], [0.0, m - p.Z_wdot, -p.Z_qdot], [m * zg, -p.M_wdot, p.Iyy - p.M_qdot]]
    )
    forces = np.array(  # rows (X, Z, M), columns (w, q, θ)
        [
            [0.0, 0.0, -(p.weight - p.buoyancy)],
            [p.Z_uw * u, (p.Z_uq + m) * u, 0.0],
            [p.M_uw * u, p.M_uq * u, -zg * p.weight],
        ]
    )
    accelerations = np.linalg.solve(inertia, forces)[1:]  # (ẇ, q̇) rows
    c = accelerations
    # det(sI − A) for A = [[c00, c01, c02], [c10, c11, c12], [0, 1, 0]], expanded by hand
    polynomial = [
        1.0,
        -(c[0, 0] + c[1, 1]),
        c[0, 0] * c[1, 1] - c[0, 1] * c[1, 0] - c[1, 2],
        c[0, 0] * c[1, 2] - c[0, 2] * c[1, 0],
    ]
    return np.sort_complex(np.roots(polynomial))


def test_cruise_poles_match_the_coefficients(vehicle: VehicleParameters) -> None:
    """The plant's linearised poles at 1 m/s equal those computed from the REMUS 100 coefficients.

    The lateral (v, r) and vertical (w, q, θ) blocks of the diagram's numerical Jacobian are compared
    with closed-form poles built from the vehicle data (``_lateral_poles``, ``_vertical_poles``). With
    Prestero's coefficients (``auv_drake/data/remus100.yaml``) both planes are open-loop unstable at
    cruise (the Munk moment): one unstable real lateral pole (≈ +0.66 1/s, the other ≈ −1.52), and an
    unstable oscillatory vertical pair (≈ 0.21 ± 0.44i, the third pole ≈ −1.27).
    """
    u = 1.0
    builder = DiagramBuilder()
    plant = builder.AddSystem(AuvPlant(vehicle, 0.0, np.array([15.0, 0.35, 0.25])))
    builder.ExportInput(plant.GetInputPort("actuation"), "actuation")
    builder.ExportInput(plant.GetInputPort("disturbance"), "disturbance")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    trim = np.zeros(STATE_SIZE)
    trim[5] = u
    diagram.get_input_port(0).FixValue(context, np.array([-vehicle.X_uu * u * u, 0.0, 0.0]))
    diagram.get_input_port(1).FixValue(context, np.zeros(5))

    def derivatives(state: np.ndarray) -> np.ndarray:
        context.SetContinuousState(state)
        return diagram.EvalTimeDerivatives(context).CopyToVector()

    step = 1e-8
    jacobian = np.column_stack(
        [(derivatives(trim + step * e) - derivatives(trim - step * e)) / (2 * step) for e in np.eye(10)]
    )
    lateral = np.sort_complex(np.linalg.eigvals(jacobian[np.ix_([6, 9], [6, 9])]))
    np.testing.assert_allclose(lateral, _lateral_poles(vehicle, u), atol=1e-6)
    vertical = np.sort_complex(np.linalg.eigvals(jacobian[np.ix_([7, 8, 3], [7, 8, 3])]))
    np.testing.assert_allclose(vertical, _vertical_poles(vehicle, u), atol=1e-6)
    # the physics the data file states: unstable in both planes at cruise
    assert np.all(np.abs(lateral.imag) < 1e-12) and lateral.real.min() < 0 < lateral.real.max()
    unstable = vertical[vertical.real > 0]
    assert len(unstable) == 2 and np.all(np.abs(unstable.imag) > 0)


def test_plant_saturates_actuation(vehicle: VehicleParameters) -> None:
    """An actuation beyond the limits acts exactly like the limit itself."""
    initial = np.zeros(STATE_SIZE)
    initial[5] = 1.0
    limits = np.array([15.0, 0.35, 0.25])
    outputs = []
    for actuation in ([100.0, 2.0, -3.0], [15.0, 0.35, -0.25]):
        builder = DiagramBuilder()
        plant = builder.AddSystem(AuvPlant(vehicle, 0.0, limits, initial))
        builder.ExportInput(plant.GetInputPort("actuation"))
        builder.ExportInput(plant.GetInputPort("disturbance"))
        diagram = builder.Build()
        context = diagram.CreateDefaultContext()
        diagram.get_input_port(0).FixValue(context, np.array(actuation))
        diagram.get_input_port(1).FixValue(context, np.zeros(5))
        outputs.append(diagram.EvalTimeDerivatives(context).CopyToVector())
    np.testing.assert_allclose(outputs[0], outputs[1], rtol=0, atol=0)
    assert outputs[0][5] > 0  # thrust does act


def test_current_enters_through_relative_velocity(vehicle: VehicleParameters) -> None:
    """A vehicle drifting with the current at zero thrust feels no hydrodynamic force: moving with
    a 0.3 m/s current and zero relative velocity is an equilibrium (z_g = 0, neutral buoyancy)."""
    level = vehicle.replace(z_g=0.0)
    current = np.array([0.2, -0.1, 0.05])
    yaw, pitch = 0.4, -0.1
    rotation = Rotation.from_euler("ZYX", [yaw, pitch, 0.0]).as_matrix()
    body = rotation.T @ current
    builder = DiagramBuilder()
    initial = np.concatenate([[0, 0, 0, pitch, yaw], body, [0, 0]])
    plant = builder.AddSystem(AuvPlant(level, 0.2, np.array([15.0, 0.35, 0.25]), initial))
    builder.ExportInput(plant.GetInputPort("actuation"))
    builder.ExportInput(plant.GetInputPort("disturbance"))
    builder.ExportInput(plant.GetInputPort("current_velocity"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    diagram.get_input_port(0).FixValue(context, np.zeros(3))
    diagram.get_input_port(1).FixValue(context, np.zeros(5))
    diagram.get_input_port(2).FixValue(context, current)
    xdot = diagram.EvalTimeDerivatives(context).CopyToVector()
    np.testing.assert_allclose(xdot[:3], current, atol=1e-12)
    np.testing.assert_allclose(xdot[5:], 0.0, atol=1e-12)
    diagram.get_input_port(2).FixValue(context, np.zeros(3))  # still water: drag decelerates it
    assert diagram.EvalTimeDerivatives(context).CopyToVector()[5] < 0
