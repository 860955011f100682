# The shipped scenarios in each environment preset (docs/scenarios.md): the paper's first two
# experiments and its 200-quadrotor letters, in the ideal world, in a motion-capture hall and in
# an open field with wind and decimetre GNSS. The safety layer keeps each environment's tracking
# tube, so the formations grow (2.7 times indoors, 4.4 outdoors); outdoors the five quads start
# 4 m up (the tube keeps references about 2 m off the ground there), and the letters fly the
# field course of paper_200_msl_field.yaml, whose cylinders and distances fit letters that large.
#
#   drake-vrb sweep diagrams/sweeps/presets.yaml      # out/presets/: a row and four plots per run
scenario: ../paper_exp2_obstacles.yaml
outputs: {plots: true}
families:
  - {name: exp1 ideal, scenario: ../paper_exp1_five_quads.yaml}
  - {name: exp1 indoor_mocap, scenario: ../paper_exp1_five_quads.yaml, grid: {environment.preset: [indoor_mocap]}}
  - {name: exp1 outdoor_gps, scenario: ../paper_exp1_five_quads.yaml,
     grid: {environment.preset: [outdoor_gps], "initial_vrb.position[2]": [4.0]}}
  - {name: exp2 ideal}
  - {name: exp2 indoor_mocap, grid: {environment.preset: [indoor_mocap]}}
  - {name: exp2 outdoor_gps, grid: {environment.preset: [outdoor_gps], "initial_vrb.position[2]": [4.0]}}
  - {name: letters ideal, scenario: ../paper_200_msl.yaml}
  - {name: letters indoor_mocap, scenario: ../paper_200_msl_field.yaml, grid: {environment.preset: [indoor_mocap]}}
  - {name: letters outdoor_gps, scenario: ../paper_200_msl_field.yaml}
