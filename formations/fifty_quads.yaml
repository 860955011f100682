# 50-quad formation library: a 5 x 10 grid, a circle and the letter X, every neighbour 1.2 m
# apart (the five-quad set's spacing, for the randomized safety battery's 50-quad sessions).
#
# Schema (drake_vrb/formations/library.py module docstring; loaded with pydrake.common.yaml.yaml_load):
#   num_quads: N                    every formation has exactly N points
#   safety_diameter: D              m; no two quads closer than D, in formations and transformations
#   transformation_duration: T      s; default duration of library.transformation(a, b)
#   formations: list of
#     name: unique string
#     exactly one of
#       positions: [[x, y, z], ...]  m, VRB frame (x forward, y left, z up), centroid at the origin
#       generator: {kind: text|line|polygon|circle|grid|pyramid|sphere, <that generator's params>}
#       points_file: file.csv        x,y,z rows, relative to this file
#     edges: [[i, j], ...]           optional neighbour edges for drawing (computed if absent)
#
# Safety diameter 0.6 m suits Drake's default quadrotor; 1.2 m > 2 sqrt(2) (D / 2) = 0.85 m, so
# CAPT's straight synchronised transformations are collision-free (`drake-vrb formations check`
# verifies all six).
num_quads: 50
safety_diameter: 0.6
transformation_duration: 8.0
formations:
  - name: Grid
    generator: {kind: grid, spacing: 1.2, columns: 10}
  - name: Circle
    generator: {kind: circle, spacing: 1.2}
  - name: X
    generator: {kind: text, text: X, spacing: 1.2}
