"""Geometry of a potential: one grid type (:mod:`.grid`), one chunked host evaluator
(:mod:`.evaluate`), one Newton projection onto m = 0 (:mod:`.projection`), meshes
(:mod:`.meshing`, :mod:`.narrow_band`), scales, 2-D contours, measures of a belief against
the truth, the variance field near the surface, random objects, particles and point clouds
(:mod:`.point_clouds`). Imports no robot code."""
