# Five quads in a Trapezoid flown through a gate (two posts and a lintel) and under a beam, all
# boxes, inside a fenced hall: the formation narrows to pass between the posts, dips under the
# beam and relaxes back; the operator then pushes on into the fence and the swarm stops short of
# it. Every obstacle is one of Drake's shapes in the diagram's SceneGraph.
num_quads: 5
formations: ../formations/five_quads.yaml
initial_formation: Trapezoid
initial_vrb: {position: [-6.0, 0.0, 1.5], yaw: 0.0}
obstacles:
  - {shape: box, name: left post, position: [0.0, 1.55, 1.5], size: [0.3, 0.3, 3.0]}
  - {shape: box, name: right post, position: [0.0, -1.55, 1.5], size: [0.3, 0.3, 3.0]}
  - {shape: box, name: lintel, position: [0.0, 0.0, 2.85], size: [0.3, 3.4, 0.3]}
  - {shape: box, name: beam, position: [5.0, 0.0, 2.05], size: [0.4, 8.0, 0.3], rpy: [0.0, 0.0, 0.2]}
flight_volume:
  ceiling: 4.0
  inclusion: {polygon: [[-10.0, -5.0], [12.0, -5.0], [12.0, 5.0], [-10.0, 5.0]]}
operator:
  interpolation: linear
  # [t, roll, pitch, yaw_rate, throttle]: forward through the gate, under the beam, into the fence.
  joystick:
    - [0.0, 0.0, 0.0, 0.0, 0.0]
    - [1.0, 0.0, 0.8, 0.0, 0.0]
    - [26.0, 0.0, 0.8, 0.0, 0.0]
    - [27.0, 0.0, 0.0, 0.0, 0.0]
duration: 30.0
fields: {obstacle_gain: 3.0, obstacle_sigma: 0.4, obstacle_clearance: 0.3, obstacle_cutoff: 1.2}
vrb_dynamics: {obstacle_field: {gain: 0.3, sigma_along: 1.5, sigma_across: 0.5}}
