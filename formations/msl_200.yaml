# 200-quad formation library: the letters M, S and L of the paper's Fig. 7 simulation.
#
# Schema (drake_vrb/formations/library.py module docstring; loaded with pydrake.common.yaml.yaml_load):
#   num_quads: N                    every formation has exactly N points
#   safety_diameter: D              m; no two quads closer than D, in formations and transformations
#   transformation_duration: T      s; default duration of library.transformation(a, b)
#   formations: list of
#     name: unique string
#     exactly one of
#       positions: [[x, y, z], ...]  m, VRB frame (x forward, y left, z up), centroid at the origin
#                                    (or add recenter: true to subtract the centroid)
#       generator: {kind: text|line|polygon|circle|grid|pyramid|sphere, <that generator's params>}
#       points_file: file.csv        x,y,z rows, relative to this file
#     edges: [[i, j], ...]           optional neighbour edges for drawing (computed if absent)
#
# Letters lie in the VRB x-y plane (read from above, x right, y up, as in Fig. 7), bold DejaVu
# Sans, 200 points spread evenly over each glyph at least 1.0 m apart (the text is sized
# automatically: about 20-30 m across). Safety diameter 0.6 m suits Drake's default quadrotor;
# 1.0 m > 2 sqrt(2) (D / 2) = 0.85 m, so CAPT's straight synchronised paths are collision-free.
num_quads: 200
safety_diameter: 0.6
transformation_duration: 10.0
formations:
  - name: M
    generator: {kind: text, text: M, spacing: 1.0}
  - name: S
    generator: {kind: text, text: S, spacing: 1.0}
  - name: L
    generator: {kind: text, text: L, spacing: 1.0}
