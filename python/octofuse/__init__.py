"""octofuse: fuse depth cameras and 2D lasers into one OctoMap occupancy octree.

The map a user needs is :class:`OccupancyMap`; sensors and their presets live in
:mod:`octofuse.sensors`.
"""

from octofuse.map import InsertResult, MapFileError, MapStats, OccupancyMap
from octofuse.sensors import (
    HDL_32E,
    HDL_64E,
    KINECT_V1,
    OS1_64,
    OS1_128,
    VLP_16,
    TUM_FREIBURG1,
    TUM_FREIBURG2,
    TUM_FREIBURG3,
    URG_04LX,
    UTM_30LX,
    XTION_PRO_LIVE,
    DepthCamera,
    LaserScanner,
    LidarScanner,
    Rig,
)

__version__ = "0.1.0"

__all__ = [
    "OccupancyMap", "InsertResult", "MapStats", "MapFileError", "DepthCamera", "LaserScanner",
    "Rig", "KINECT_V1", "XTION_PRO_LIVE", "TUM_FREIBURG1", "TUM_FREIBURG2", "TUM_FREIBURG3",
    "URG_04LX", "UTM_30LX", "LidarScanner", "VLP_16", "HDL_32E", "HDL_64E", "OS1_64",
    "OS1_128", "__version__",
]
