# A 5000-quad drone-show library: the word "VRB", a globe, and the number "5000".
#
# Schema: drake_vrb/formations/library.py (as formations/msl_200.yaml). Every formation is made
# by the library's generators when the file is loaded (about 1.5 s for the three): the text with
# the 'lattice' method (a triangular lattice of 1.0 m pitch clipped by the bold DejaVu Sans
# glyphs, sized automatically: "VRB" is about 155 m x 50 m, "5000" about 190 m x 45 m), the
# globe as a Fibonacci sphere whose closest quads are 1.0 m apart (radius 23 m). Spacing 1.0 m
# > 2 sqrt(2) (D / 2) = 0.85 m for the safety diameter D = 0.6 m, so CAPT's straight
# synchronised transformations from rest are collision-free.
#
# The globe's drawing edges are left empty: Delaunay edges of points on a sphere (all of them
# on its hull, a degenerate case for Qhull) take about 14 s for 5000 points; the show is drawn
# without edges anyway.
num_quads: 5000
safety_diameter: 0.6
transformation_duration: 12.0
formations:
  - name: VRB
    generator: {kind: text, text: VRB, spacing: 1.0}
  - name: Globe
    generator: {kind: sphere, spacing: 1.0}
    edges: []
  - name: "5000"
    generator: {kind: text, text: "5000", spacing: 1.0}
