"""Real datasets, each one small module behind one iterator of captures, and the registry
that recognises them (:func:`open_input`, :func:`detect`, :func:`dataloaders`).

Adding a dataset kind is one module holding ``DATALOADER`` (see :mod:`.registry`) and its
name in ``registry.ORDER``.
"""

from octofuse.datasets.carmen import CarmenLog
from octofuse.datasets.generic import GenericFolder
from octofuse.datasets.hokuyo import HokuyoLog
from octofuse.datasets.kitti import KittiScans
from octofuse.datasets.octomap_graph import OctomapGraph
from octofuse.datasets.octomap_log import OctomapLog
from octofuse.datasets.pcd import PcdFile
from octofuse.datasets.pcl_grabber import PclGrabber
from octofuse.datasets.redwood import Redwood
from octofuse.datasets.registry import Dataloader, dataloaders, detect, open_input
from octofuse.datasets.scannet import ScanNet
from octofuse.datasets.seven_scenes import SevenScenes
from octofuse.datasets.slambook import Slambook
from octofuse.datasets.threedmatch import ThreeDMatch
from octofuse.datasets.tum import TumRgbd

__all__ = ["TumRgbd", "SevenScenes", "ThreeDMatch", "Redwood", "ScanNet", "Slambook",
           "PclGrabber", "GenericFolder", "HokuyoLog", "CarmenLog", "OctomapGraph",
           "OctomapLog", "PcdFile", "KittiScans", "RosBag", "Dataloader", "dataloaders",
           "detect", "open_input"]


def __getattr__(name):
    if name == "RosBag":  # rosbags is imported only when a bag is read
        from octofuse.datasets.rosbag import RosBag

        return RosBag
    raise AttributeError(name)
