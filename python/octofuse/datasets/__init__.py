"""Real datasets, each one small module behind one iterator of captures."""

from octofuse.datasets.carmen import CarmenLog
from octofuse.datasets.hokuyo import HokuyoLog
from octofuse.datasets.tum import TumRgbd

__all__ = ["TumRgbd", "HokuyoLog", "CarmenLog"]
