"""Hover linearization of the flight core with Drake's ``Linearize``.

The closed loop is ``SwarmQuadrotorPlant(1)`` + continuous ``FlatnessController(1)`` + a
constant hover flat reference: a purely continuous diagram (12 states) that Drake converts
to AutoDiffXd and linearizes at the hover equilibrium. The open-loop plant is linearized
with the hover rotor input fixed (12 states, 4 inputs) for the controllability check.
"""

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, ControllabilityMatrix, IsControllable, Linearize
from scipy.linalg import expm

from drake_vrb.quadrotor.controller import FlatnessController
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.plant import SwarmQuadrotorPlant, hover_state
from drake_vrb.quadrotor.se3 import ControllerGains


def hover_flat_reference(position=(0.0, 0.0, 1.0), yaw=0.0):
    """``(1, 5, 4)`` flat-output jet of hovering at ``position`` (m) with ``yaw`` (rad)."""
    position = np.asarray(position, dtype=float)
    if position.shape != (3,):
        raise ValueError(f"hover position: expected 3 numbers, got shape {position.shape}")
    flat = np.zeros((1, 5, 4))
    flat[0, 0, :3] = position
    flat[0, 0, 3] = float(yaw)
    return flat


def linearize_hover(params=None, gains=None, position=(0.0, 0.0, 1.0), yaw=0.0):
    """Closed-loop (plant + continuous controller) LinearSystem at hover (12 states, no ports).

    ``Linearize`` also checks (to 1e-6) that the operating point is an equilibrium.
    """
    params = QuadrotorParams.drake_default() if params is None else params
    gains = ControllerGains() if gains is None else gains
    builder = DiagramBuilder()
    plant = builder.AddSystem(SwarmQuadrotorPlant(1, params))
    controller = builder.AddSystem(FlatnessController(1, params, gains))
    reference = builder.AddSystem(ConstantVectorSource(hover_flat_reference(position, yaw).reshape(-1)))
    builder.Connect(reference.get_output_port(0), controller.get_flat_reference_input_port())
    builder.Connect(plant.get_state_output_port(), controller.get_state_input_port())
    builder.Connect(controller.get_rotor_thrusts_output_port(), plant.get_rotor_thrusts_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant.set_swarm_state(plant.GetMyMutableContextFromRoot(context), hover_state([position], [yaw]))
    return Linearize(diagram, context)


def closed_loop_eigenvalues(params=None, gains=None, position=(0.0, 0.0, 1.0), yaw=0.0):
    """Eigenvalues ``(12,)`` (complex) of the hover closed loop's A matrix."""
    return np.linalg.eigvals(linearize_hover(params, gains, position, yaw).A())


def linearize_open_loop_hover(params=None, position=(0.0, 0.0, 1.0), yaw=0.0):
    """Open-loop SwarmQuadrotorPlant(1) LinearSystem at hover: A (12x12), B (12x4)."""
    params = QuadrotorParams.drake_default() if params is None else params
    plant = SwarmQuadrotorPlant(1, params)
    context = plant.CreateDefaultContext()
    plant.set_swarm_state(context, hover_state([position], [yaw]))
    plant.get_rotor_thrusts_input_port().FixValue(context, np.full(4, params.hover_rotor_thrust))
    return Linearize(plant, context)


def controllability(params=None, position=(0.0, 0.0, 1.0), yaw=0.0):
    """(rank of the controllability matrix, Drake's IsControllable) of the open loop at hover."""
    system = linearize_open_loop_hover(params, position, yaw)
    matrix = ControllabilityMatrix(system)
    # Scale-aware rank: singular values relative to the largest.
    singular = np.linalg.svd(matrix, compute_uv=False)
    rank = int(np.sum(singular > singular[0] * 1e-12))
    return rank, bool(IsControllable(system))


def controller_state_gain(params=None, gains=None, position=(0.0, 0.0, 1.0), yaw=0.0):
    """``(4, 12)`` Jacobian of the controller's rotor command w.r.t. the state at hover
    (Drake ``Linearize`` of the continuous FlatnessController with the hover reference)."""
    params = QuadrotorParams.drake_default() if params is None else params
    gains = ControllerGains() if gains is None else gains
    controller = FlatnessController(1, params, gains)
    context = controller.CreateDefaultContext()
    controller.get_flat_reference_input_port().FixValue(
        context, hover_flat_reference(position, yaw).reshape(-1))
    controller.get_state_input_port().FixValue(context, hover_state([position], [yaw])[0])
    linear = Linearize(controller, context,
                       input_port_index=controller.get_state_input_port().get_index(),
                       output_port_index=controller.get_rotor_thrusts_output_port().get_index())
    return linear.D()


def sampled_closed_loop_eigenvalues(period, params=None, gains=None,
                                    position=(0.0, 0.0, 1.0), yaw=0.0):
    """Eigenvalues ``(12,)`` of the hover loop with the controller sampled at ``period`` s.

    Plant discretized exactly with a zero-order hold (matrix exponential), command
    ``u_k = u0 + K (x_k - x0)``: x_{k+1} = (A_d + B_d K) x_k. Stable iff all |z| < 1.
    """
    if not (np.isfinite(period) and period > 0):
        raise ValueError(f"period: expected a positive number, got {period!r}")
    plant = linearize_open_loop_hover(params, position, yaw)
    A, B = plant.A(), plant.B()
    K = controller_state_gain(params, gains, position, yaw)
    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = A, B
    phi = expm(block * period)
    return np.linalg.eigvals(phi[:n, :n] + phi[:n, n:] @ K)
