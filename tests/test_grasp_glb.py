"""Grasp scenes as glTF binaries (`ragrasp.sim.grasp_mesh`, `ragrasp render -o x.glb`): the file loads
back with trimesh, holds named hand and object nodes, and the hand sits where MuJoCo's forward
kinematics put it, around the object (a hand drawn at the wrong pose or left at the origin fails)."""

from __future__ import annotations

import numpy as np
import trimesh

from ragrasp.cli import main
from ragrasp.sim.grasp_mesh import GraspMeshes, save_grasp_glb
from ragrasp.synthesis.heuristic import power_grasps
from tests.shapes import box_asset
from tests.test_render import _pose


def _box_distance(points: np.ndarray, half: float) -> np.ndarray:
    """Signed distance of ``points`` to the axis-aligned cube of half-size ``half`` at the origin."""
    q = np.abs(points) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def _world(scene: trimesh.Scene, prefix: str) -> np.ndarray:
    """Every vertex of the nodes whose name starts with ``prefix``, in the file's world frame."""
    out = []
    for node in scene.graph.nodes_geometry:
        if node.startswith(prefix):
            transform, geom = scene.graph.get(node)
            out.append(trimesh.transform_points(scene.geometry[geom].vertices, transform))
    return np.concatenate(out)


def test_glb_loads_back_with_named_hand_and_object_nodes_around_the_object(tmp_path):
    asset = box_asset()
    pose = power_grasps(asset, 1, seed=0).squeeze[0]  # a closed power grasp: fingers on the cube
    path = save_grasp_glb(asset, pose, tmp_path / "a.glb", {"record_id": "r0", "type_id": 1})
    assert path.read_bytes()[:4] == b"glTF"
    scene = trimesh.load(path)
    names = set(scene.graph.nodes_geometry)
    assert "object/cube" in names and "hand/robot0:V_palm" in names and "hand/robot0:V_thdistal" in names
    assert sum(n.startswith("hand/") for n in names) >= 20  # palm, 5 fingers' phalanges, thumb base
    assert scene.metadata.get("record_id") == "r0"
    hand, obj = _world(scene, "hand/"), _world(scene, "object/")
    # the object is the 5 cm cube at the origin, turned +z -> +y for glTF
    np.testing.assert_allclose(obj.min(0), [-0.025] * 3, atol=1e-6)
    np.testing.assert_allclose(obj.max(0), [0.025] * 3, atol=1e-6)
    dist = _box_distance(hand, 0.025)
    assert dist.min() < 0.004  # the hand touches the cube (within 4 mm: mesh vertices, not the surface)
    assert np.mean(dist < 0.0) < 0.1  # and is not drawn inside it (the squeeze presses the visual skin in a little)
    assert dist.max() < 0.3  # the whole hand is around the object, nothing left at a far origin
    # the palm sits where MuJoCo put it (object frame z up -> glTF y up)
    m = GraspMeshes(asset)
    palm = next(p for p in m.parts(pose) if p.name == "hand/robot0:V_palm")
    want = trimesh.transform_points(palm.vertices, palm.transform)
    got = _world(scene, "hand/robot0:V_palm")
    np.testing.assert_allclose(got, want[:, [0, 2, 1]] * [1, 1, -1], atol=1e-5)


def test_parts_follow_the_pose(tmp_path):
    asset = box_asset()
    m = GraspMeshes(asset)
    a, b = _pose(), _pose()
    b[:3] += [0.0, 0.0, 0.05]  # the wrist 5 cm higher
    pa = {p.name: p for p in m.parts(a)}
    pb = {p.name: p for p in m.parts(b)}
    dz = pb["hand/robot0:V_palm"].transform[:3, 3] - pa["hand/robot0:V_palm"].transform[:3, 3]
    np.testing.assert_allclose(dz, [0, 0, 0.05], atol=1e-9)
    np.testing.assert_allclose(pb["object/cube"].transform, pa["object/cube"].transform)  # the object stays put


def test_render_refuses_an_unknown_suffix_before_any_work(tmp_path, capsys):
    grasps = tmp_path / "g.parquet"
    grasps.write_bytes(b"not read")
    assert main(["render", str(grasps), "-o", str(tmp_path / "a.jpg")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "a.jpg" in err and ".glb" in err and ".png" in err
    assert not (tmp_path / "a.jpg").exists()
