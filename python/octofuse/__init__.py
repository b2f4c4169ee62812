"""octofuse: fuse depth cameras and 2D lasers into one OctoMap occupancy octree.

The map a user needs is :class:`OccupancyMap`; sensors and their presets live in
:mod:`octofuse.sensors`.
"""

from octofuse.map import InsertResult, MapFileError, MapStats, OccupancyMap
from octofuse.sensors import (
    KINECT_V1,
    TUM_FREIBURG1,
    TUM_FREIBURG2,
    TUM_FREIBURG3,
    URG_04LX,
    UTM_30LX,
    XTION_PRO_LIVE,
    DepthCamera,
    LaserScanner,
    Rig,
)

__version__ = "0.1.0"

__all__ = [
    "OccupancyMap", "InsertResult", "MapStats", "MapFileError", "DepthCamera", "LaserScanner",
    "Rig", "KINECT_V1", "XTION_PRO_LIVE", "TUM_FREIBURG1", "TUM_FREIBURG2", "TUM_FREIBURG3",
    "URG_04LX", "UTM_30LX", "__version__",
]
