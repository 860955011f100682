"""V1, the paper's obstacle field on the Virtual Rigid Body itself (eq. 2-3).

V1 acts on the VRB's commanded horizontal velocity (world frame) so that the operator's swarm
slows and steers away from obstacles; the quads' own fields (V2, ``drake_vrb.fields``) keep
them off the cylinders. Obstacles are ``(K, 3)`` rows ``[x, y, radius]`` (world, m) of
vertical infinite cylinders (:func:`v1_field`, the paper's horizontal field) or any other
shape of a ShapeTable (:func:`v1_shapes`, the same field in three dimensions); the flight
volume's planes are kept by :mod:`drake_vrb.vrb.boundary_limit`.
"""

import dataclasses
import math

import numpy as np

from drake_vrb.geometry.queries import near_entries
from drake_vrb.math.checks import as_obstacles, check_non_negative, check_positive


@dataclasses.dataclass
class VrbFieldParams:
    """V1 (eq. 2-3): the VRB's own obstacle field, acting on its commanded velocity.

    Attributes:
        gain: B (m/s), magnitude at the cylinder surface. Choose it below the VRB's top stick
            speed so the operator can always overcome it (the VRB is virtual; the quads' own
            V2 keeps them off the obstacle) -- ``VrbDynamicsParams`` checks this.
        sigma_along: sigma_1 (m), Gaussian width along the heading v_hat.
        sigma_across: sigma_2 (m), width across the heading (smaller: passing sideways is
            repelled less than heading straight at the obstacle, Fig. 6 left).
        still_speed: m/s. v_hat = normalize(v_cmd + still_speed * heading): the commanded
            velocity's direction when moving, the VRB's heading (yaw) when (nearly) still,
            blended continuously in between.
    """

    gain: float = 0.6
    sigma_along: float = 1.5
    sigma_across: float = 0.5
    still_speed: float = 0.05

    def __post_init__(self):
        check_non_negative(self.gain, "VrbFieldParams.gain")
        for name in ("sigma_along", "sigma_across", "still_speed"):
            check_positive(getattr(self, name), f"VrbFieldParams.{name}")


def v1_field(p_xy, velocity_xy, obstacles, params=None, heading_xy=None):
    """VRB obstacle field, eq. (2)-(3), world frame, horizontal.

    Args:
        p_xy: ``(2,)`` VRB horizontal position (world, m).
        velocity_xy: ``(2,)`` the VRB's commanded horizontal velocity (world, m/s); its
            direction is the heading v_hat of eq. (3).
        obstacles: ``(K, 3)`` ``[x, y, radius]``.
        params: VrbFieldParams.
        heading_xy: ``(2,)`` unit vector used for v_hat when the VRB is (nearly) still
            (default: +x). v_hat = normalize(velocity + still_speed * heading).
    Returns:
        ``(2,)`` repulsion (m/s): ``sum_k B exp(-d_k^T Sigma^-1 d_k) (p - o_k)/|p - o_k|`` with
        ``d_k`` the vector from the cylinder SURFACE to p (the radial offset shortened by the
        radius), Sigma^-1 = [v_hat, v_hat_perp] diag(1/2 sigma_1^2, 1/2 sigma_2^2) [..]^T.
        Zero at an obstacle's axis (direction undefined). The sum's magnitude is limited to
        B, so that it stays below the operator's top speed for any layout of obstacles.
    """
    params = VrbFieldParams() if params is None else params
    obstacles = as_obstacles(obstacles)
    heading = (1.0, 0.0) if heading_xy is None else heading_xy
    return v1_field_unchecked(np.asarray(p_xy, dtype=float), velocity_xy, obstacles, params, heading)


def v1_field_unchecked(p_xy, velocity_xy, obstacles, params, heading_xy, cap=True):
    """:func:`v1_field` without argument validation (``obstacles`` already checked); ``cap``
    False leaves the sum unlimited (to add other shapes' pushes first)."""
    if obstacles.shape[0] == 0 or params.gain == 0.0:
        return np.zeros(2)
    hx, hy = float(heading_xy[0]), float(heading_xy[1])
    dx = float(velocity_xy[0]) + params.still_speed * hx
    dy = float(velocity_xy[1]) + params.still_speed * hy
    speed = math.hypot(dx, dy)
    if speed > 1e-12:
        hx, hy = dx / speed, dy / speed
    v_hat, v_perp = np.array([hx, hy]), np.array([-hy, hx])
    offset = p_xy[None, :] - obstacles[:, :2]  # (K, 2)
    centre_distance = np.hypot(offset[:, 0], offset[:, 1])
    if centre_distance.min() > 1e-12:
        unit = offset / centre_distance[:, None]
    else:  # on an axis the direction is undefined: no push from that obstacle
        safe = np.where(centre_distance > 1e-12, centre_distance, 1.0)
        unit = np.where(centre_distance[:, None] > 1e-12, offset / safe[:, None], 0.0)
    surface = np.maximum(centre_distance - obstacles[:, 2], 0.0)
    along = surface * (unit @ v_hat)
    across = surface * (unit @ v_perp)
    exponent = (along ** 2 / (2.0 * params.sigma_along ** 2)
                + across ** 2 / (2.0 * params.sigma_across ** 2))
    magnitude = params.gain * np.exp(-exponent)
    field = magnitude @ unit
    # Eq. (2) sums the obstacles' pushes: two close posts add up to nearly 2 B. The sum is
    # limited to B, which stays below the top stick speed, so the operator can always push
    # through (the paper's requirement on B_k, made to hold for the sum).
    if not cap:
        return field
    total = math.hypot(field[0], field[1])
    return field * (params.gain / total) if total > params.gain else field


def v1_shapes(p, velocity, table, params, heading_xy):
    """V1 of the shapes of a ShapeTable (any of Drake's shapes; the flight volume's fence
    pieces other than its planes), world frame, 3-D, not limited.

    The paper's eq. (2)-(3) in three dimensions: the push B exp(-d^T Sigma^-1 d) along the
    outward normal n at the shape's nearest point, with d = (distance to the surface) n and
    Sigma^-1 = v_hat v_hat^T / 2 sigma_1^2 + (I - v_hat v_hat^T) / 2 sigma_2^2, v_hat the
    direction of the commanded velocity ``velocity`` ``(3,)`` (the VRB's heading
    ``heading_xy`` when still). Shapes farther than sqrt(60) max(sigma) push less than
    1e-13 B and are left out. ``p`` ``(3,)``: the VRB origin (world, m). Returns ``(3,)`` m/s.
    """
    if len(table) == 0 or params.gain == 0.0:
        return np.zeros(3)
    direction = np.asarray(velocity, float) + params.still_speed * np.array([heading_xy[0], heading_xy[1], 0.0])
    speed = np.linalg.norm(direction)
    v_hat = direction / speed if speed > 1e-12 else np.array([heading_xy[0], heading_xy[1], 0.0])
    reach = math.sqrt(60.0) * max(params.sigma_along, params.sigma_across)
    _, _, distance, normal = near_entries(table, np.asarray(p, float)[None], reach)
    if distance.size == 0:
        return np.zeros(3)
    offset = np.maximum(distance, 0.0)[:, None] * normal
    along = offset @ v_hat
    across_sq = np.maximum(np.einsum("md,md->m", offset, offset) - along ** 2, 0.0)
    exponent = along ** 2 / (2.0 * params.sigma_along ** 2) + across_sq / (2.0 * params.sigma_across ** 2)
    return (params.gain * np.exp(-exponent)) @ normal


def limited(field, gain):
    """``field`` scaled down to the magnitude ``gain`` if it is longer (eq. 2's sum, limited so
    the operator can always push through)."""
    total = float(np.linalg.norm(field))
    return field * (gain / total) if total > gain else field
