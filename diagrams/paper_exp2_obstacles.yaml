# The paper's Experiment II (Sec. VI-C, Fig. 9): five quads in a Trapezoid flown by the operator
# through two cylinders of different radii. The formation deforms around obstacle 2 (passing it
# on both sides), its corner is squeezed, one quad comes close to obstacle 1 without collision,
# and the formation relaxes back once clear.
num_quads: 5
formations: ../formations/five_quads.yaml
initial_formation: Trapezoid
initial_vrb: {position: [-6.0, 0.0, 1.5], yaw: 0.0}
obstacles:
  - {center: [-1.0, 1.6], radius: 0.3}    # obstacle 1, small, near the left flank
  - {center: [2.5, 0.1], radius: 0.45}    # obstacle 2, in the middle of the path
operator:
  interpolation: linear
  # [t, roll, pitch, yaw_rate, throttle]: forward through both obstacles, then brake.
  joystick:
    - [0.0, 0.0, 0.0, 0.0, 0.0]
    - [1.0, 0.0, 0.8, 0.0, 0.0]
    - [14.0, 0.0, 0.8, 0.0, 0.0]
    - [15.0, 0.0, 0.0, 0.0, 0.0]
duration: 25.0
# Quad-level fields reach 1.2 m past a cylinder's surface, so the formation parts around
# obstacle 2 instead of being pushed aside as a whole; V1 only slows the VRB.
fields: {obstacle_gain: 3.0, obstacle_sigma: 0.4, obstacle_clearance: 0.3, obstacle_cutoff: 1.2}
vrb_dynamics: {obstacle_field: {gain: 0.3, sigma_along: 1.5, sigma_across: 0.5}}
