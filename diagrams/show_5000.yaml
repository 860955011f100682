# A 5000-quad show flown as one Virtual Rigid Body: the word "VRB" becomes a globe, the globe
# flies sideways and turns as it passes through two cylinders (the quads part round them and
# close up again), and, clear of them, it becomes the number "5000". One operator script
# drives it all (sticks and two formation requests).
#
# Sizes: the words lie along the VRB's x axis, "VRB" about 155 m x 50 m and "5000" about
# 190 m x 45 m; the globe has a radius of 23 m. The VRB keeps its heading along the words and
# flies to its left (+y), so each transformation sweeps only the strip the swarm already covers
# and both happen in open space, at least 7 m from any cylinder: a transformation's straight
# synchronised paths (CAPT) cross wherever the formations lie, and are not meant to be bent
# round obstacles. They take 56 s so that no quad moves faster than the safety layer's brake
# can stop from inside the acceleration box (3.8 m/s at the default brake_rate; a faster
# transformation is noted at load and its fastest quads are held back). The cylinders meet
# the globe at 2.5 m/s.
#
# Cost: see the README's performance section (both transformations are planned by the dense
# CAPT assignment, for now the longest part of the run at this size).
num_quads: 5000
formations: ../formations/show_5000.yaml
initial_formation: VRB
transformation_duration: 56.0   # s: paths up to about 85 m, peak 3.7 m/s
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
    - [57.0, 0.0, 0.0, 0.0, 0.0]
    - [60.0, -1.0, 0.0, 0.0, 0.0]
    - [66.0, -1.0, 0.0, 0.0, 0.0]
    - [68.0, -1.0, 0.0, 1.0, 0.0]
    - [74.0, -1.0, 0.0, 1.0, 0.0]
    - [76.0, -1.0, 0.0, -1.0, 0.0]
    - [82.0, -1.0, 0.0, -1.0, 0.0]
    - [84.0, -1.0, 0.0, 0.0, 0.0]
    - [102.0, -1.0, 0.0, 0.0, 0.0]
    - [106.0, -0.4, 0.0, 0.0, 0.0]
    - [116.0, -0.4, 0.0, 0.0, 0.0]
    - [118.0, 0.0, 0.0, 0.0, 0.0]
  formation_requests:
    - {time: 0.5, formation: Globe}
    - {time: 98.0, formation: "5000"}
duration: 156.0
vrb_dynamics: {e1: 7.5, e3: 0.18, a: 3.0, alpha: 3.0}   # top speed 2.5 m/s, top yaw rate 0.06 rad/s
rates: {controller: 0.015625, planning: 0.015625}   # 64 Hz, as the 200-quad scenario
# No edges (5000 quads read as solid shapes); 4 replay frames per second (the replay
# interpolates between them) keep the recording, and the memory it takes, bounded.
visualization: {edges: false, period: 0.25}
