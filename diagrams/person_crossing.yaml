# A person walks across the path of a 5 x 10 grid of quads flying down a hall at 1.5 m: a moving
# obstacle (a capsule as tall as a person) on scripted keyframes, with the bounds the safety
# layer certifies against (2 m/s, 2 m/s^2 for any point of it). The grid makes way for where
# the person can be within the next 1.3 s and closes again behind them.
num_quads: 50
formations: ../formations/fifty_quads.yaml
initial_formation: Grid
initial_vrb: {position: [-12.0, 0.0, 1.5], yaw: 0.0}
obstacles:
  - shape: capsule
    name: person
    radius: 0.25
    length: 1.3
    motion:
      max_speed: 1.8
      max_acceleration: 1.0
      planar: true
      keyframes:
        - {time: 0.0, position: [2.0, -10.0, 0.9]}
        - {time: 8.0, position: [2.0, -10.0, 0.9]}
        - {time: 24.0, position: [2.0, 10.0, 0.9]}
flight_volume:
  inclusion: {polygon: [[-30.0, -16.0], [35.0, -16.0], [35.0, 16.0], [-30.0, 16.0]]}
operator:
  interpolation: linear
  joystick:
    - [0.0, 0.0, 0.0, 0.0, 0.0]
    - [1.0, 0.0, 1.0, 0.0, 0.0]
    - [22.0, 0.0, 1.0, 0.0, 0.0]
    - [23.0, 0.0, 0.0, 0.0, 0.0]
duration: 28.0
