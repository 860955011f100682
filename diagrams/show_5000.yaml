# A 5000-quad show flown as one Virtual Rigid Body: the word "VRB" flies forward and parts round
# a cylinder, becomes a globe that turns as it passes a second one, and ends as "5000" flying on
# past a third. One operator script drives it all (sticks and two formation requests).
#
# Sizes: the letters span about 155 m (VRB) and 190 m (5000); the globe has a radius of 23 m.
# The cylinders are placed on the flown path, each cutting through part of the formation that
# meets it. Yaw is slow (top yaw rate 0.06 rad/s): the tips of a 155 m wide word move at
# 4.7 m/s when it turns at that rate.
#
# Cost: see the README's performance section (the two transformations are planned by the
# dense CAPT assignment, the longest part of the run at this size for now).
num_quads: 5000
formations: ../formations/show_5000.yaml
initial_formation: VRB
initial_vrb: {position: [0.0, 0.0, 30.0], yaw: 0.0}
obstacles:
  - {center: [88.0, 10.0], radius: 3.0}    # in the way of the "B"
  - {center: [100.0, -10.0], radius: 2.5}  # passed by the turning globe
  - {center: [150.0, 30.0], radius: 3.0}   # met by the "5000"
operator:
  interpolation: linear
  # [t, roll, pitch, yaw_rate, throttle]: forward at 2 m/s, turn left while the globe passes
  # the second cylinder, slow down for the last transformation.
  joystick:
    - [0.0, 0.0, 0.0, 0.0, 0.0]
    - [2.0, 0.0, 1.0, 0.0, 0.0]
    - [26.0, 0.0, 1.0, 0.0, 0.0]
    - [28.0, 0.0, 0.8, 1.0, 0.0]
    - [42.0, 0.0, 0.8, 1.0, 0.0]
    - [44.0, 0.0, 0.6, 0.0, 0.0]
    - [58.0, 0.0, 0.6, 0.0, 0.0]
    - [60.0, 0.0, 0.0, 0.0, 0.0]
  formation_requests:
    - {time: 14.0, formation: Globe}
    - {time: 38.0, formation: "5000"}
duration: 60.0
vrb_dynamics: {e1: 6.0, e3: 0.18, a: 3.0, alpha: 3.0}   # top speed 2 m/s, top yaw rate 0.06 rad/s
# The 200-quad scenario's fields (dense letters part round cylinders; see paper_200_msl.yaml).
fields: {obstacle_gain: 7.0, obstacle_parting: true, smoothing_rate: 12.0, swarm_gain: 5.0,
         swarm_clearance: 0.5, swarm_guard_smoothed: true}
rates: {controller: 0.015625, planning: 0.015625}   # 64 Hz, as the 200-quad scenario
# No edges (5000 quads read as solid shapes); 8 replay frames per second (the replay
# interpolates between them) keep the recording and its memory bounded.
visualization: {edges: false, period: 0.125}
