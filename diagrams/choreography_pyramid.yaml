# A choreographed VRB (Sec. III): no operator on the sticks; keyframes give the VRB trajectory
# (minimum snap through position and ZYX Euler-angle keyframes) and the formation requests are
# scripted. The five quads rise into a Pyramid, which then rolls, pitches and yaws in place --
# the full SO(3) VRB attitude of Prop. 1/2 -- and flies off in a Line.
num_quads: 5
formations: ../formations/five_quads.yaml
initial_formation: Pentagon
operator:
  keyframes:
    - {time: 0.0, position: [0.0, 0.0, 1.5], euler: [0.0, 0.0, 0.0]}
    - {time: 4.0, position: [0.0, 0.0, 2.5], euler: [0.0, 0.0, 0.0]}
    - {time: 7.0, position: [0.0, 0.0, 2.5], euler: [0.35, 0.0, 0.8]}
    - {time: 10.0, position: [0.0, 0.0, 2.5], euler: [0.0, 0.35, 1.6]}
    - {time: 13.0, position: [0.0, 0.0, 2.5], euler: [0.0, 0.0, 1.6]}
    - {time: 19.0, position: [-5.0, 4.0, 2.0], euler: [0.0, 0.0, 1.6]}
  formation_requests:
    - {time: 0.0, formation: Pyramid}
    - {time: 13.5, formation: Line}
duration: 20.0
