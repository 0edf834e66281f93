"""Geometry of a potential: grids, level sets, meshes, surface points, measures of a belief
against the truth, and particles on the potential. Imports no robot code."""
