"""One count, one meaning: finest-resolution voxels (the same in memory and in any saved
file) against nodes and leaves (of the tree as stored), agreeing wherever printed."""

import json



from conftest import ROOT, room_cloud
from octofuse import OccupancyMap
from octofuse.cli import main

EXAMPLES = ROOT / "data" / "examples"


def test_voxels_do_not_depend_on_pruning_or_the_file(tmp_path):
    m = OccupancyMap(0.1)
    m.insert_point_cloud(room_cloud(3000, 1), origin=(0, 0, 1))
    st = m.stats
    counts = m.voxel_counts()
    assert counts["occupied"] == round(st.occupied_volume / 0.1 ** 3) > 0
    # expanded leaves are the finest voxels
    assert counts["occupied"] == len(m.occupied_voxels(expand=True)[0])
    assert counts["free"] == len(m.free_voxels(expand=True)[0])
    for fmt in ("bt", "ot"):
        saved = OccupancyMap.load(m.save(tmp_path / f"m.{fmt}"))
        assert saved.voxel_counts() == counts
    bt = OccupancyMap.load(tmp_path / "m.bt").stats
    assert bt.leaves <= st.leaves and bt.nodes <= st.nodes  # the .bt: max-likelihood, pruned
    assert counts["free"] > st.free_leaves  # pruned free leaves cover several voxels


def test_convert_and_info_print_the_same_counts(tmp_path, capsys):
    out = tmp_path / "k.bt"
    assert main(["convert", str(EXAMPLES / "kinect_frame.npz"), "-o", str(out), "--json"]) == 0
    convert = json.loads(capsys.readouterr().out)
    assert main(["info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    keys = ("occupied_voxels", "free_voxels", "nodes", "leaves", "occupied_leaves", "free_leaves")
    assert {k: convert[k] for k in keys} == {k: info[k] for k in keys}
    assert info["free_voxels"] > info["free_leaves"]  # leaves are pruned, voxels not
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "voxels: cells of the finest resolution" in text and "occupied_leaves" in text


def test_scored_count_is_labelled_and_within_the_tree(tmp_path, capsys):
    assert main(["demo", "-o", str(tmp_path / "d"), "-r", "0.1", "--no-plots", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    for r in report["maps"][:3]:
        tree = OccupancyMap.load(tmp_path / "d" / f"{r['name']}.bt")
        assert 0 < r["scores"]["map_occupied"] <= tree.voxel_counts()["occupied"]
    assert main(["demo", "-o", str(tmp_path / "d"), "-r", "0.1", "--no-plots"]) == 0
    table = capsys.readouterr().out
    assert " occupied_scored " in table.splitlines()[1]
    assert "occupied_scored: voxels the map holds occupied among the scored cells" in table

