# A 5000-quad show flown as one Virtual Rigid Body: the word "VRB" becomes a globe, the globe
# flies sideways and turns as it passes through two cylinders (the quads part round them and
# close up again), and, clear of them, it becomes the number "5000". One operator script
# drives it all (sticks and two formation requests).
#
# Sizes: the words lie along the VRB's x axis, "VRB" about 155 m x 50 m and "5000" about
# 190 m x 45 m; the globe has a radius of 23 m. The VRB keeps its heading along the words and
# flies to its left (+y), so each transformation sweeps only the strip the swarm already covers
# and both happen in open space, at least 7 m from any cylinder: a transformation's straight
# synchronised paths (CAPT) cross wherever the formations lie, up to 10 m/s here, and are
# not meant to be bent round obstacles. The cylinders meet the globe at 2.5 m/s.
#
# Cost: see the README's performance section (both transformations are planned by the dense
# CAPT assignment, for now the longest part of the run at this size).
num_quads: 5000
formations: ../formations/show_5000.yaml
initial_formation: VRB
transformation_duration: 20.0   # s: the longest paths are about 85 m (peak 10 m/s, 1.5 m/s^2)
initial_vrb: {position: [0.0, 0.0, 30.0], yaw: 0.0}
obstacles:
  - {center: [-14.0, 42.0], radius: 2.5}   # cuts the globe's shell while it turns left
  - {center: [4.0, 62.0], radius: 2.0}     # ... and while it turns back
operator:
  interpolation: linear
  # [t, roll, pitch, yaw_rate, throttle]: hold while "VRB" becomes the globe, fly left at
  # 2.5 m/s (roll -1), turn left then back (yaw stick +1 then -1: 25 degrees at the most),
  # slow to 1 m/s while the globe becomes "5000", stop.
  joystick:
    - [0.0, 0.0, 0.0, 0.0, 0.0]
    - [17.0, 0.0, 0.0, 0.0, 0.0]
    - [20.0, -1.0, 0.0, 0.0, 0.0]
    - [26.0, -1.0, 0.0, 0.0, 0.0]
    - [28.0, -1.0, 0.0, 1.0, 0.0]
    - [34.0, -1.0, 0.0, 1.0, 0.0]
    - [36.0, -1.0, 0.0, -1.0, 0.0]
    - [42.0, -1.0, 0.0, -1.0, 0.0]
    - [44.0, -1.0, 0.0, 0.0, 0.0]
    - [62.0, -1.0, 0.0, 0.0, 0.0]
    - [66.0, -0.4, 0.0, 0.0, 0.0]
    - [76.0, -0.4, 0.0, 0.0, 0.0]
    - [78.0, 0.0, 0.0, 0.0, 0.0]
  formation_requests:
    - {time: 0.5, formation: Globe}
    - {time: 58.0, formation: "5000"}
duration: 80.0
vrb_dynamics: {e1: 7.5, e3: 0.18, a: 3.0, alpha: 3.0}   # top speed 2.5 m/s, top yaw rate 0.06 rad/s
rates: {controller: 0.015625, planning: 0.015625}   # 64 Hz, as the 200-quad scenario
# No edges (5000 quads read as solid shapes); 4 replay frames per second (the replay
# interpolates between them) keep the recording, and the memory it takes, bounded.
visualization: {edges: false, period: 0.25}
