"""Evaluation: ground-truth scenes, the depth/laser simulator, metrics against ground truth,
the papers' fusion baselines, the fusion experiment and its plots.

Everything here sits above the mapping API (it builds and scores :class:`octofuse.OccupancyMap`
trees); nothing below imports from here.
"""
