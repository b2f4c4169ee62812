"""The notebooks run top to bottom (their last cells assert the findings)."""

from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


@pytest.mark.parametrize("name", ["kinect_laser_fov_min_range", "xtion_lab_fusion_methods",
                                  "real_data", "sensor_models_fusion"])
def test_notebook_runs(name, tmp_path, monkeypatch):
    monkeypatch.setenv("OCTOFUSE_FIGURES", str(tmp_path))
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), "stored with outputs"
    client = nbclient.NotebookClient(nb, timeout=120, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOKS)}})
    client.execute()
    figures = list(tmp_path.glob("*.png"))
    from conftest import SHARED_DATA
    assert figures or (name == "real_data" and not SHARED_DATA.is_dir())
