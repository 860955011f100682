# The randomized safety battery in the real world: seeded random operator sessions of 5 and 50
# quads in the indoor_mocap and outdoor_gps environments (wind, drag, motor lag, model error,
# a sensed estimate, downwash) at their default settings -- random sticks, full stick at a
# cylinder, the throttle held fully down, a fenced-in flight under a ceiling, random boxes,
# spheres and crossing movers, quads that fail. The safety layer keeps its tracking tube (the
# formations are scaled to it); outdoors the swarm starts 4 m up (the tube keeps references
# about 2 m off the ground there). Every table row reports collisions, ground contacts, fence
# breaches, the flown margins and the tracking error against the tube's allowance.
#
#   drake-vrb sweep diagrams/sweeps/real_world_battery.yaml     # or benchmarks/bench_safety.py --real-world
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
  - {name: indoor random sticks, scenario: battery_5_quads.yaml, grid: {environment.preset: [indoor_mocap]},
     sessions: {count: 8, first_seed: 0}}
  - {name: indoor full stick, scenario: battery_5_quads.yaml, grid: {environment.preset: [indoor_mocap]},
     sessions: {count: 4, first_seed: 1000, full_stick: true, duration: 20.0}}
  - {name: indoor throttle down, scenario: battery_5_quads.yaml, grid: {environment.preset: [indoor_mocap]},
     sessions: {count: 4, first_seed: 2000, throttle_down: true, duration: 20.0}}
  - {name: indoor fenced, scenario: battery_5_quads.yaml, grid: {environment.preset: [indoor_mocap]},
     sessions: {count: 4, first_seed: 3000, fenced: true}}
  - {name: indoor faults, scenario: battery_5_quads.yaml, grid: {environment.preset: [indoor_mocap]},
     sessions: {count: 4, first_seed: 4000, num_faults: [1, 1]}}
  - {name: outdoor random sticks, scenario: battery_5_quads.yaml,
     grid: {environment.preset: [outdoor_gps], "initial_vrb.position[2]": [4.0]}, sessions: {count: 8, first_seed: 0}}
  - {name: outdoor full stick, scenario: battery_5_quads.yaml,
     grid: {environment.preset: [outdoor_gps], "initial_vrb.position[2]": [4.0]},
     sessions: {count: 4, first_seed: 1000, full_stick: true, duration: 20.0}}
  - {name: outdoor throttle down, scenario: battery_5_quads.yaml,
     grid: {environment.preset: [outdoor_gps], "initial_vrb.position[2]": [4.0]},
     sessions: {count: 4, first_seed: 2000, throttle_down: true, duration: 20.0}}
  - {name: outdoor fenced, scenario: battery_5_quads.yaml,
     grid: {environment.preset: [outdoor_gps], "initial_vrb.position[2]": [4.0]},
     sessions: {count: 4, first_seed: 3000, fenced: true}}
  - {name: outdoor shapes and movers, scenario: battery_5_quads.yaml,
     grid: {environment.preset: [outdoor_gps], "initial_vrb.position[2]": [4.0]},
     sessions: {count: 4, first_seed: 5000, num_shapes: [1, 3], num_movers: [1, 2]}}
  - {name: 50 quads indoor, scenario: battery_50_quads.yaml, grid: {environment.preset: [indoor_mocap]},
     sessions: {count: 3, first_seed: 0}}
  - {name: 50 quads outdoor, scenario: battery_50_quads.yaml,
     grid: {environment.preset: [outdoor_gps], "initial_vrb.position[2]": [4.0]}, sessions: {count: 3, first_seed: 0}}
