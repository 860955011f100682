# The paper's Experiment I (Sec. VI-B, Fig. 8): one operator flies five quads and picks
# formations with the joystick's buttons. The swarm starts in a Trapezoid (a), transforms (b)
# into a Line (c), rotates in place in the Line (d), transforms (e) into a Pentagon (f), then
# into a Pyramid (g), and finally rotates in place in the Pyramid (h) -- while the operator
# steers it forward and back.
num_quads: 5
formations: ../formations/five_quads.yaml
initial_formation: Trapezoid
initial_vrb: {position: [0.0, 0.0, 1.5], yaw: 0.0}
operator:
  interpolation: linear
  # [t, roll, pitch, yaw_rate, throttle]
  joystick:
    - [0.0, 0.0, 0.0, 0.0, 0.0]
    - [2.0, 0.0, 0.5, 0.0, 0.0]      # (b) forward while transforming into the Line
    - [6.0, 0.0, 0.5, 0.0, 0.0]
    - [7.0, 0.0, 0.0, 0.0, 0.0]
    - [8.0, 0.0, 0.0, 0.8, 0.0]      # (d) rotate in place, counter-clockwise
    - [13.0, 0.0, 0.0, 0.8, 0.0]
    - [14.0, 0.0, 0.0, 0.0, 0.0]
    - [15.0, 0.0, -0.4, 0.0, 0.0]    # (e) back off while transforming into the Pentagon
    - [19.0, 0.0, -0.4, 0.0, 0.0]
    - [20.0, 0.0, 0.0, 0.0, 0.2]     # (g) climb a little while forming the Pyramid
    - [24.0, 0.0, 0.0, 0.0, 0.2]
    - [25.0, 0.0, 0.0, 0.0, 0.0]
    - [26.0, 0.0, 0.0, -0.8, 0.0]    # (h) rotate in place, clockwise
    - [32.0, 0.0, 0.0, -0.8, 0.0]
    - [33.0, 0.0, 0.0, 0.0, 0.0]
  formation_requests:
    - {time: 2.0, formation: Line}
    - {time: 14.5, formation: Pentagon}
    - {time: 20.0, formation: Pyramid}
duration: 36.0
