# The paper's 200-quadrotor letters (Fig. 7) on a course with room for the real world: the
# same flight as paper_200_msl.yaml -- "M" through obstacle 1, "S" formed on the way to
# obstacle 2, then "L" -- with the formations four times as large (2.4 m between quads: what
# the safety layer's tracking tube needs outdoors, docs/scenarios.md) and the course, its
# cylinders and the stick's speed scaled to match. Flown in outdoor_gps by default; the
# presets sweep (diagrams/sweeps/presets.yaml) flies it in each environment.
num_quads: 200
formations: ../formations/msl_200.yaml
formation_scale: 0.0   # as large as the tracking tube needs: 4.3 in outdoor_gps
transformation_duration: 20.0
initial_formation: M
initial_vrb: {position: [-120.0, 0.0, 4.0], yaw: 0.0}
obstacles:
  - {center: [-24.0, 20.0], radius: 6.0}     # obstacle 1
  - {center: [56.0, -16.0], radius: 8.0}     # obstacle 2
operator:
  interpolation: linear
  # [t, roll, pitch, yaw_rate, throttle]: forward through obstacle 1 in "M", "S" on the way to
  # obstacle 2, then "L" and a stop (no turn: at this size a turn would ask too much of the
  # outermost quads).
  joystick:
    - [0.0, 0.0, 0.0, 0.0, 0.0]
    - [2.0, 0.0, 0.8, 0.0, 0.0]
    - [60.0, 0.0, 0.8, 0.0, 0.0]
    - [64.0, 0.0, 0.0, 0.0, 0.0]
  formation_requests:
    - {time: 24.0, formation: S}
    - {time: 52.0, formation: L}
duration: 75.0
vrb_dynamics: {e1: 9.0, e3: 0.3, a: 3.0, alpha: 3.0}   # top speed e1 / a = 3 m/s; a slow yaw for the outermost quads
visualization: {edges: false}
rates: {controller: 0.015625, planning: 0.015625}
environment: {preset: outdoor_gps}
fault_detection: {error: 1.0}   # a healthy estimate trails its reference by up to 0.7 m here (the tube)
