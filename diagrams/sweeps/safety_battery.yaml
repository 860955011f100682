# The randomized safety battery: 86 seeded random operator sessions over 5, 50 and 200 quads
# with the default fields, the inputs nobody tuned for. Each session draws random sticks
# (held 1.5 s each, throttle within +-0.3) or holds the pitch stick fully forward, 1 to 3
# formation requests of random formations at random times, and 2 to 4 cylinders of radius
# 0.3-1.5 m placed on the path the VRB flies in a dry run (straight ahead of it for full stick),
# none within 1.5 m of the initial formation. Further families add random boxes and spheres on
# the path, people and aircraft crossing it, quads that fail, the throttle held fully down and
# a fenced-in flight under a ceiling. The table's collisions, ground contacts, fence breaches,
# min_obstacle_clearance and min_separation columns are what a safety layer must improve
# (real_world_battery.yaml flies the same kinds of session in wind and with sensing errors).
#
#   drake-vrb sweep diagrams/sweeps/safety_battery.yaml          # out/safety_battery/
#
# 200-quad runs take several seconds each; the whole battery takes minutes on two cores.
sessions:
  duration: 30.0
  stick_period: 1.5
  throttle: 0.3
  num_requests: [1, 3]
  num_cylinders: [2, 4]
  radius: [0.3, 1.5]
  start_clearance: 1.5
  earliest: 3.0
families:
  - {name: 5 quads random sticks, scenario: battery_5_quads.yaml, sessions: {count: 16, first_seed: 0}}
  - {name: 5 quads full stick, scenario: battery_5_quads.yaml,
     sessions: {count: 8, first_seed: 1000, full_stick: true, duration: 20.0}}
  - {name: 50 quads random sticks, scenario: battery_50_quads.yaml, sessions: {count: 12, first_seed: 0}}
  - {name: 50 quads full stick, scenario: battery_50_quads.yaml,
     sessions: {count: 6, first_seed: 1000, full_stick: true, duration: 20.0}}
  - {name: 200 quads random sticks, scenario: battery_200_quads.yaml, sessions: {count: 12, first_seed: 0}}
  - {name: 200 quads full stick, scenario: battery_200_quads.yaml,
     sessions: {count: 6, first_seed: 1000, full_stick: true}}   # 30 s: the letters are 25 m long
  - {name: 5 quads shapes, scenario: battery_5_quads.yaml,
     sessions: {count: 4, first_seed: 5000, num_shapes: [2, 4], num_cylinders: [0, 1]}}
  - {name: 5 quads movers, scenario: battery_5_quads.yaml, sessions: {count: 4, first_seed: 6000, num_movers: [1, 2]}}
  - {name: 5 quads faults, scenario: battery_5_quads.yaml, sessions: {count: 4, first_seed: 4000, num_faults: [1, 2]}}
  - {name: 5 quads throttle down, scenario: battery_5_quads.yaml,
     sessions: {count: 4, first_seed: 2000, throttle_down: true, duration: 20.0}}
  - {name: 5 quads fenced, scenario: battery_5_quads.yaml, sessions: {count: 4, first_seed: 3000, fenced: true}}
  - {name: 50 quads shapes and movers, scenario: battery_50_quads.yaml,
     sessions: {count: 3, first_seed: 5000, num_shapes: [1, 3], num_movers: [1, 2]}}
  - {name: 50 quads faults, scenario: battery_50_quads.yaml, sessions: {count: 3, first_seed: 4000, num_faults: [1, 3]}}
