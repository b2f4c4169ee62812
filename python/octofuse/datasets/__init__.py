"""Real datasets, each one small module behind one iterator of captures."""

from octofuse.datasets.carmen import CarmenLog
from octofuse.datasets.hokuyo import HokuyoLog
from octofuse.datasets.tum import TumRgbd

__all__ = ["TumRgbd", "HokuyoLog", "CarmenLog", "RosBag"]


def __getattr__(name):
    if name == "RosBag":  # rosbags is imported only when a bag is read
        from octofuse.datasets.rosbag import RosBag

        return RosBag
    raise AttributeError(name)
