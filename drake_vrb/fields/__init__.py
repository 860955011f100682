"""The quads' layered vector fields (V0, V2, V3; Sec. V), the system that smooths them into a
C4 local reference per quad, and the safety layer."""
