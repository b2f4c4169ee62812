"""Optional dependencies: a missing extra is one line naming it, in the API and the CLI."""

import sys

import numpy as np
import pytest

from conftest import ROOT
from octofuse._support.extras import MissingExtraError
from octofuse.cli import main


@pytest.fixture
def without(monkeypatch):
    """Makes ``import NAME`` (and its submodules) fail, as when the extra is not installed."""
    def hide(name):
        for mod in [m for m in sys.modules if m == name or m.startswith(name + ".")]:
            monkeypatch.delitem(sys.modules, mod)
        monkeypatch.setitem(sys.modules, name, None)
    return hide


def test_simulator_without_open3d(without):
    from octofuse.eval.scenes import bundled
    from octofuse.eval.simulator import Simulator
    without("open3d")
    with pytest.raises(MissingExtraError) as e:
        Simulator(bundled("corridor"))
    assert str(e.value) == "the simulator needs open3d-cpu: pip install 'octofuse[sim]'"
    assert isinstance(e.value, ImportError)


def test_ply_and_plots_and_bags_without_their_extras(without, tmp_path):
    from octofuse.datasets.registry import open_input
    from octofuse.eval import plots
    without("open3d")
    # .ply clouds are read by octofuse's own parser: no extra needed
    (cloud,) = open_input(ROOT / "data" / "examples" / "room_cloud.ply")
    assert cloud.points.shape[1] == 3 and len(cloud.points) > 1000
    without("matplotlib")
    with pytest.raises(MissingExtraError, match=r"plots needs matplotlib: pip install 'octofuse\[plots\]'"):
        plots.plot_recall_vs_distance(None, tmp_path / "r.png")
    without("rosbags")
    (tmp_path / "run.bag").write_bytes(b"#ROSBAG V2.0\n")
    with pytest.raises(MissingExtraError, match=r"pip install 'octofuse\[ros\]'"):
        open_input(tmp_path / "run.bag")


def test_rerun_logging_without_its_extra(without, tmp_path):
    from octofuse import OccupancyMap, viewer
    from octofuse.viewer.recording import write_recording
    without("rerun")
    m = OccupancyMap(0.1)
    with pytest.raises(MissingExtraError) as e:
        viewer.log_map(m)
    assert str(e.value) == "Rerun logging needs rerun-sdk: pip install 'octofuse[viz]'"
    with pytest.raises(MissingExtraError, match=r"octofuse\[viz\]"):
        write_recording(tmp_path / "m.rrd", lambda rec: None)
    assert list(tmp_path.iterdir()) == []


def test_the_mapping_api_needs_no_extra(without):
    for name in ("open3d", "matplotlib", "rosbags", "rerun"):
        without(name)
    from octofuse import KINECT_V1, OccupancyMap
    from octofuse.datasets.registry import open_input
    m = OccupancyMap(0.1)
    for capture in open_input(ROOT / "data" / "examples" / "kinect_frame.npz"):
        capture.insert_into(m)
    assert m.voxel_counts()["occupied"] > 0 and KINECT_V1.width == 640


@pytest.mark.parametrize("module, args, extra", [
    ("open3d", ["simulate", "corridor", "-o", "{tmp}/sim"], "sim"),
    ("matplotlib", ["demo", "-o", "{tmp}/demo"], "plots"),
    ("matplotlib", ["view", "{tmp}/m.bt", "--png", "{tmp}/m.png"], "plots"),
    ("rerun", ["view", "{tmp}/m.bt", "--rerun", "{tmp}/m.rrd"], "viz"),
    ("rerun", ["view", "{tmp}/m.bt", "--rerun"], "viz"),
    ("rerun", ["convert", str(ROOT / "data" / "examples" / "kinect_frame.npz"), "-o", "{tmp}/k.bt",
               "--rerun", "{tmp}/k.rrd"], "viz"),
    ("rerun", ["demo", "-o", "{tmp}/demo", "--no-plots", "--rerun", "{tmp}/d.rrd"], "viz"),
])
def test_cli_names_the_extra(without, capsys, tmp_path, module, args, extra):
    from octofuse import OccupancyMap
    m = OccupancyMap(0.1)
    m.insert_point_cloud(np.array([[1.0, 0.0, 0.0]]), origin=(0, 0, 0))
    m.save(tmp_path / "m.bt")
    without(module)
    assert main([a.format(tmp=tmp_path) for a in args]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("octofuse: error: ")
    assert err[0].endswith(f"pip install 'octofuse[{extra}]'")
