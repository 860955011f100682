# The randomized safety battery: 60 seeded random operator sessions over 5, 50 and 200 quads
# with the default fields, the inputs nobody tuned for. Each session draws random sticks
# (held 1.5 s each, throttle within +-0.3) or holds the pitch stick fully forward, 1 to 3
# formation requests of random formations at random times, and 2 to 4 cylinders of radius
# 0.3-1.5 m placed on the path the VRB flies in a dry run (straight ahead of it for full stick),
# none within 1.5 m of the initial formation. The table's collisions, min_obstacle_clearance and
# min_separation columns are what a safety layer must improve.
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
