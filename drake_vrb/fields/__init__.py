"""The quads' layered vector fields (V0, V2, V3; Sec. V) and the system that smooths them into a
C4 local reference per quad."""
