"""Array layouts that the systems exchange, with named indices (SI units throughout).

Frames: world W (z up); the VRB frame V (x forward, y left, z up; origin at the formation's
centroid); the body frame B of a quad (Drake's QuadrotorPlant: +x nose, +y left, +z up).

* Jets: a quantity and its time derivatives of order 0..JET_ORDER stacked on one axis, e.g.
  the local positions of N quads ``(N, 5, 3)`` (N quads, derivative order 0..4, xyz).
* Quadrotor state (12 per quad), Drake's QuadrotorPlant convention: ``[x, y, z, roll, pitch,
  yaw, xdot, ydot, zdot, rolldot, pitchdot, yawdot]`` -- Euler-angle RATES in 9..11, not body
  rates. The swarm state ``(N, 12)`` is flattened quad-major to ``12 N``.
* Flat outputs (20 per quad): the jet ``(5, 4)`` of ``[x, y, z, yaw]`` (world), flattened
  C-order, so entry ``4 k + i`` is derivative order k of component i (:func:`flat_index`).
* VRB jet (30): ``(2, 5, 3)``, ``[VRB_POSITION]`` p_WV and ``[VRB_EULER]`` the ZYX Euler
  angles ``[roll, pitch, yaw]`` of R_WV, each with derivatives 0..4.
* Rotor inputs (4 per quad): Drake's ``u`` ("+" layout), ``(N, 4)`` flattened to ``4 N``.
"""

JET_ORDER = 4
JET_SIZE = JET_ORDER + 1
XYZ = 3

STATE_SIZE = 12
POSITION = slice(0, 3)
RPY = slice(3, 6)
VELOCITY = slice(6, 9)
RPY_RATES = slice(9, 12)
YAW = 5  # state index of the ZYX yaw

ROTOR_COUNT = 4

FLAT_OUTPUTS = 4  # x, y, z, yaw
FLAT_YAW = 3
FLAT_SIZE = JET_SIZE * FLAT_OUTPUTS
LOCAL_JET_SIZE = JET_SIZE * XYZ  # one quad's (5, 3) local-position jet

VRB_POSITION = 0
VRB_EULER = 1
EULER_YAW = 2  # index of yaw in [roll, pitch, yaw]
VRB_JET_SIZE = 2 * JET_SIZE * XYZ
# In the flattened VRB jet: the Euler-angle block starts here, and the yaw jet is
# ``vrb[VRB_YAW_ENTRIES]`` (derivative orders 0..4).
VRB_EULER_OFFSET = JET_SIZE * XYZ
VRB_YAW_ENTRIES = slice(VRB_EULER_OFFSET + EULER_YAW, VRB_JET_SIZE, XYZ)

# s; the default period of every discrete stage: an exact binary fraction, so all periodic
# events of a diagram fall on one time grid.
DEFAULT_PERIOD = 1.0 / 128.0


def flat_index(order, component):
    """Entry of derivative ``order`` of flat component ``component`` (0..3 = x, y, z, yaw) in
    one quad's 20 flat outputs -- also the row of the component-major ``(20, N)`` layout."""
    return FLAT_OUTPUTS * order + component


# Operator input (drake_vrb.operator_input): the raw stick command of every operator source
# and the stick filter's output that drives the VRB source.
COMMAND_NAMES = ("roll", "pitch", "yaw_rate", "throttle")
COMMAND_SIZE = len(COMMAND_NAMES)
FILTERED_NAMES = ("roll", "roll_dot", "pitch", "pitch_dot", "yaw", "yaw_rate", "throttle",
                  "throttle_dot")
FILTERED_COMMAND_SIZE = len(FILTERED_NAMES)
FILTERED_ROLL, FILTERED_PITCH, FILTERED_YAW, FILTERED_YAW_RATE, FILTERED_THROTTLE = (
    FILTERED_NAMES.index(name) for name in ("roll", "pitch", "yaw", "yaw_rate", "throttle"))
# formation_request (2): [request_id, formation_index]; a new request = request_id increases.
FORMATION_REQUEST_SIZE = 2
REQUEST_ID, REQUESTED_FORMATION = 0, 1
