"""The port contract of every operator source, scripted or live, declared once.

An operator source is a Drake ``LeafSystem`` with two output ports:

* ``operator_command`` (4): ``[roll, pitch, yaw_rate, throttle]``, each in [-1, 1], the raw stick
  signal that ``JoystickFilter`` consumes (paper Sec. IV: roll phi_J, pitch theta_J, yaw rate
  psi_dot_J and thrust f_J). Sign convention (the "operator convention", docs/teleop.md):

  - ``roll`` +1 = stick full right = bank right (positive roll about the forward body x axis in
    Drake's x-forward, y-left, z-up frame tilts the thrust toward -y, i.e. to the right);
  - ``pitch`` +1 = stick full forward = nose down (positive pitch about body +y tilts the thrust
    toward +x), i.e. fly forward;
  - ``yaw_rate`` +1 = full counter-clockwise yaw seen from above (positive rate about world +z,
    i.e. turn LEFT); twisting a stick to the right therefore gives a negative yaw rate;
  - ``throttle`` +1 = climb, 0 = hold altitude, -1 = descend (a velocity command, so the
    neutral/lost-input command 0 means hover).

  All zeros is the neutral command: the VRB source's filter chain brakes the VRB to a hover.
* ``formation_request`` (2): ``[request_id, formation_index]``. A new request is signalled by
  ``request_id`` increasing (a sampled signal cannot carry events); ``formation_index`` indexes
  the scenario's ``FormationLibrary.names`` and is -1 before the first request.

Timing convention (exact replay). A live source's output is its discrete state: the command
polled at tick ``t_k`` is seen by other discrete systems from their first update AFTER ``t_k``
(Drake computes all discrete updates at one time from the pre-update state). The scripted
operator uses the same zero-order-hold convention -- sample ``j`` takes effect for ``t > t_j``
and a formation request at time ``t_r`` counts for ``t > t_r`` -- so a recorded session replayed
from its ``operator.yaml`` feeds every discrete consumer bit-identical values.
"""

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_vrb.math.layouts import COMMAND_NAMES, COMMAND_SIZE, FORMATION_REQUEST_SIZE

__all__ = ["COMMAND_NAMES", "COMMAND_SIZE", "NEUTRAL_COMMAND", "OperatorSource"]

NEUTRAL_COMMAND = np.zeros(COMMAND_SIZE)


class OperatorSource(LeafSystem):
    """Base class of the operator sources: declares the two output ports of the contract (module
    docstring) and their accessors. Subclasses call :meth:`_declare_operator_ports` once.

    .. pydrake_system::

        name: OperatorSource
        output_ports:
        - operator_command
        - formation_request
    """

    def _declare_operator_ports(self, calc_command, calc_request, prerequisites_of_calc):
        self._command_port = self.DeclareVectorOutputPort(
            "operator_command", COMMAND_SIZE, calc_command, prerequisites_of_calc=prerequisites_of_calc)
        self._request_port = self.DeclareVectorOutputPort(
            "formation_request", FORMATION_REQUEST_SIZE, calc_request,
            prerequisites_of_calc=prerequisites_of_calc)

    def get_operator_command_output_port(self):
        return self._command_port

    def get_formation_request_output_port(self):
        return self._request_port
