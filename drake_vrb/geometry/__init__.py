"""Obstacle geometry: convex shapes, the flight volume and moving obstacles, with the signed
distances and support functions the fields and the safety layer use, registered in Drake's
SceneGraph."""
