# The paper's 200-quadrotor letters (diagrams/paper_200_msl.yaml), with failures mid-flight: a
# quad of the "M" loses a motor just before the first cylinder and falls, one in the "S" freezes
# in place while the letter flies on, and one drifts off. Each is found failed from its
# tracking error and becomes a moving obstacle the others keep clear of: the falling one's
# keep-out reaches down along its fall, the frozen one is left behind as a post the "S" parts
# round.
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
faults:
  - {quad: 17, time: 8.0, kind: motor_loss}
  - {quad: 101, time: 22.0, kind: frozen}
  - {quad: 150, time: 33.0, kind: drifting, drift_speed: 0.5}
vrb_dynamics: {e1: 6.0, a: 3.0, alpha: 3.0}   # top speed e1 / a = 2 m/s
visualization: {edges: false}   # the letters read better without their edges
rates: {controller: 0.015625, planning: 0.015625}   # 64 Hz: 6x faster than 128 Hz, stable (docs)
