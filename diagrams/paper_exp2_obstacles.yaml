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
    - [1.0, 0.0, 0.6, 0.0, 0.0]
    - [16.0, 0.0, 0.6, 0.0, 0.0]
    - [17.0, 0.0, 0.0, 0.0, 0.0]
duration: 22.0
