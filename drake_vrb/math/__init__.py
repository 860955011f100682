"""Shared math of every stage: derivative jets, rotations, linear chains, polynomial tables,
argument checks and the array layouts (with named indices) that the systems exchange."""
