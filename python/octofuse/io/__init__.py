"""Files: capture files (``.npz``, ``.ply``), atomic writes, and the ROS bag writer.

Readers of public datasets live in :mod:`octofuse.datasets`; map files (``.bt``/``.ot``)
are read and written by :class:`octofuse.OccupancyMap` itself.
"""
