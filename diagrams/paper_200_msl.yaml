# The paper's large-scale simulation (Sec. VI-A, Fig. 7): 200 quadrotors flown by one operator
# as one Virtual Rigid Body through the letters "M", "S" and "L", past two cylinders. The
# quads deform the letters around the cylinders with the layered vector fields (V1 slows and
# steers the VRB, V2 pushes quads off the obstacles, V3 keeps them apart) and relax back.
# Obstacle 1 cuts through all four strokes of the "M" (and the S being formed); obstacle 2
# through the S's lower bowl.
# `drake-vrb simulate` without arguments runs this file headless (the README's main job).
num_quads: 200
formations: ../formations/msl_200.yaml
initial_formation: M
initial_vrb: {position: [-30.0, 0.0, 3.0], yaw: 0.0}
obstacles:
  - {center: [-6.0, 5.0], radius: 1.5}     # obstacle 1
  - {center: [14.0, -4.0], radius: 2.0}    # obstacle 2
operator:
  interpolation: linear
  # [t, roll, pitch, yaw_rate, throttle]: forward through obstacle 1 in "M", switch to "S"
  # on the way to obstacle 2, then "L", a gentle turn and a stop.
  joystick:
    - [0.0, 0.0, 0.0, 0.0, 0.0]
    - [2.0, 0.0, 0.8, 0.0, 0.0]
    - [34.0, 0.0, 0.8, 0.0, 0.0]
    - [36.0, 0.0, 0.6, 0.3, 0.0]
    - [42.0, 0.0, 0.6, 0.3, 0.0]
    - [44.0, 0.0, 0.0, 0.0, 0.0]
  formation_requests:
    - {time: 14.0, formation: S}
    - {time: 30.0, formation: L}
duration: 50.0
vrb_dynamics: {e1: 6.0, a: 3.0, alpha: 3.0}   # top speed e1 / a = 2 m/s
visualization: {edges: false}   # the letters read better without their edges
rates: {controller: 0.015625, planning: 0.015625}   # 64 Hz: 6x faster than 128 Hz, stable (docs)
