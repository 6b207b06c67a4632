import pyarrow.parquet as pq
from PIL import Image

from ragrasp.cli import main


def test_cli_grasps_evaluate_render(tmp_path, tiny_profile_yaml, capsys):
    grasps = tmp_path / "g.parquet"
    assert main(["heuristic-grasps", "--profile", str(tiny_profile_yaml), "-o", str(grasps)]) == 0
    results = tmp_path / "r.parquet"
    assert main(["evaluate", str(grasps), "--profile", str(tiny_profile_yaml), "-o", str(results), "--workers", "1"]) == 0
    table = pq.read_table(results)
    assert table.num_rows == 4 and "success" in table.column_names
    assert "GSR" in capsys.readouterr().out
    png = tmp_path / "a.png"
    assert main(["render", str(grasps), "--profile", str(tiny_profile_yaml), "--index", "1", "--size", "64", "-o", str(png)]) == 0
    img = Image.open(png)
    assert img.size == (4 * 64, 64)  # four viewpoints side by side
    assert len(set(img.getdata())) > 10  # not a blank image
    glb = tmp_path / "a.glb"  # the same grasp as a 3D scene: the format comes from the suffix
    assert main(["render", str(grasps), "--profile", str(tiny_profile_yaml), "--index", "1", "-o", str(glb)]) == 0
    import trimesh

    scene = trimesh.load(glb)
    assert any(n.startswith("object/") for n in scene.graph.nodes_geometry)
    assert "hand/robot0:V_palm" in scene.graph.nodes_geometry and scene.metadata["record_id"]


def test_cli_errors_are_clear(tmp_path, tiny_profile_yaml, capsys):
    assert main(["evaluate", str(tmp_path / "none.parquet"), "--profile", str(tiny_profile_yaml)]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["objects", "--profile", "nope"]) == 2
    assert "unknown profile" in capsys.readouterr().err


def test_cli_export_then_import_round_trip(tmp_path, capsys):
    import numpy as np

    from ragrasp.dataset.shard import make_shard
    from ragrasp.dataset.store import read_shard, write_shard

    rng = np.random.default_rng(0)
    poses = np.zeros((3, 29))
    poses[:, 3] = 1.0
    poses[:, :3] = rng.normal(scale=0.05, size=(3, 3))
    poses[:, 7 + 1] = 0.5
    write_shard(tmp_path / "a", make_shard("mug_1", 0.08, poses, poses, poses, 1, source="synth"))
    assert main(["export", "--root", str(tmp_path / "a"), "-o", str(tmp_path / "dgb")]) == 0
    assert main(["import", "dgb", str(tmp_path / "dgb"), "--root", str(tmp_path / "b")]) == 0
    assert "3 grasps read: 3 new, 0 already present" in capsys.readouterr().out
    back = read_shard(tmp_path / "b", "mug_1/scale080")
    np.testing.assert_allclose(back.grasp, poses, atol=1e-12)
