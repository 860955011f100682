# Five-quad formation library: the paper's Fig. 4 set (Trapezoid, Line, Pentagon, Pyramid, Square).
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
# Sizes for Drake's default quadrotor (arm 0.15 m, about 0.4 m across with rotors): safety
# diameter 0.6 m, neighbours 1.2 m apart. 1.2 m > 2 sqrt(2) (D / 2) = 0.85 m, so CAPT's straight
# synchronised transformations are collision-free (Turpin et al., ref. [21]); `drake-vrb
# formations check` verifies all 20.
num_quads: 5
safety_diameter: 0.6
transformation_duration: 4.0
formations:
  - name: Trapezoid
    # Three quads in the back row, two in front, on a 1.2 m triangular lattice.
    positions: [[-0.5196, -1.2, 0.0], [-0.5196, 0.0, 0.0], [-0.5196, 1.2, 0.0],
                [0.5196, -0.6, 0.0], [0.5196, 0.6, 0.0]]
    recenter: true
  - name: Line
    generator: {kind: line, spacing: 1.2, axis: y}
  - name: Pentagon
    generator: {kind: polygon, spacing: 1.2}
  - name: Pyramid
    generator: {kind: pyramid, spacing: 1.2}
  - name: Square
    # Four corners and the centre; corner to centre 1.2 m, sides 1.7 m along x and y.
    generator: {kind: polygon, spacing: 1.2, num_sides: 4, center: true, rotation_deg: 45}
