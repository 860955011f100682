# Clearance and collisions against the VRB's top speed: the operator holds the stick fully
# forward, straight at 2 to 4 cylinders placed on the path (random seeds), while the top speed
# e1 / a sweeps 0.7 to 3 m/s (vrb_dynamics.a = 3 /s; the slowest stays above the default V1
# field's 0.6 m/s, which the operator must be able to overcome). Five and 50 quads with the
# default fields (the safety battery's bases); no formation changes, so speed is the only thing
# that varies.
#
#   drake-vrb sweep diagrams/sweeps/speed_vs_clearance.yaml
#
# plots/vrb_dynamics.e1.png charts min_obstacle_clearance, min_separation and collisions
# against e1.
grid:
  vrb_dynamics.e1: [2.1, 3.0, 4.5, 6.0, 7.5, 9.0]
sessions: {full_stick: true, duration: 20.0, num_requests: [0, 0], num_cylinders: [2, 4]}
families:
  - {name: 5 quads, scenario: battery_5_quads.yaml, sessions: {count: 8}}
  - {name: 50 quads, scenario: battery_50_quads.yaml, sessions: {count: 4}}
