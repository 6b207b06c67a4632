"""Object library: procedural set, normalisation, convex parts, mesh folder, manifest, lookup."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pyarrow.parquet as pq
import pytest
import trimesh

from ragrasp.errors import ConfigError, ObjectError, UnknownObjectError
from ragrasp.objects import (
    ALL_KINDS,
    DEFAULT_SCALES,
    ObjectSetConfig,
    RawPart,
    build_object_set,
    procedural_objects,
    read_manifest,
    scene_id,
    write_manifest,
)
from ragrasp.objects import config as config_mod
from ragrasp.objects.kinds import SINGLE_SHAPE_KINDS
from ragrasp.objects import decompose as dec
from ragrasp.objects.manifest import MANIFEST_SCHEMA
from ragrasp.objects.mesh_folder import load_mesh_parts, parse_obj_groups
from ragrasp.objects.kinds import MESH_SHAPES, PRIMITIVE_SHAPES
from ragrasp.sim.object_spec import add_object_body

N_DEFAULT = 2 * len(ALL_KINDS)


@pytest.fixture(scope="module")
def proc_set():
    return build_object_set(ObjectSetConfig(n_objects=N_DEFAULT, seed=0), cache_dir=None)


def _all_vertices(obj_set) -> list[np.ndarray]:
    return [p.vertices for a in obj_set.assets for p in a.parts]


# ------------------------------------------------------------------------------ procedural


def test_names_cycle_kinds_and_are_prefix_stable():
    objs = procedural_objects(N_DEFAULT, seed=3)
    assert [o.object_id for o in objs[:3]] == ["box_000", "cylinder_001", "sphere_002"]
    assert {o.kind for o in objs} == set(ALL_KINDS)
    few = procedural_objects(4, seed=3)
    for a, b in zip(few, objs[:4]):
        assert a.object_id == b.object_id
        assert all(np.array_equal(p.vertices, q.vertices) for p, q in zip(a.parts, b.parts))
    only = procedural_objects(3, seed=0, kinds=("capsule",))
    assert [o.object_id for o in only] == ["capsule_000", "capsule_001", "capsule_002"]


def test_unknown_kind_is_a_config_error():
    with pytest.raises(ConfigError, match="valid kinds"):
        procedural_objects(2, 0, kinds=("box", "teapot"))


def test_build_is_deterministic_and_seed_matters(proc_set):
    again = build_object_set(ObjectSetConfig(n_objects=N_DEFAULT, seed=0))
    assert [a.scene_id for a in again.assets] == [a.scene_id for a in proc_set.assets]
    assert all(np.array_equal(u, v) for u, v in zip(_all_vertices(again), _all_vertices(proc_set)))
    assert again.manifest.equals(proc_set.manifest)
    other = build_object_set(ObjectSetConfig(n_objects=N_DEFAULT, seed=1))
    differ = [
        not (u.shape == v.shape and np.allclose(u, v)) for u, v in zip(_all_vertices(other), _all_vertices(proc_set))
    ]
    assert sum(differ) > len(differ) // 2


def test_one_asset_per_object_and_scale(proc_set):
    # two slots per kind; the sphere's second is left out (every normalised sphere is one shape)
    assert len(proc_set) == (N_DEFAULT - 1) * len(DEFAULT_SCALES)
    assert proc_set.manifest.num_rows == len(proc_set)
    a = proc_set.get("box_000", 0.06)
    assert a.scene_id == "box_000/scale060" == scene_id("box_000", 0.06)
    assert proc_set.by_scene_id("mallet_008/scale120").scale == pytest.approx(0.12)


@pytest.mark.parametrize("scale", DEFAULT_SCALES)
@pytest.mark.parametrize("kind", ALL_KINDS)
def test_normalisation_per_kind_and_scale(proc_set, kind, scale):
    assets = [a for a in proc_set.assets if a.meta["kind"] == kind and a.scale == scale]
    assert len(assets) == (1 if kind in SINGLE_SHAPE_KINDS else 2)
    for a in assets:
        v = np.concatenate([p.vertices for p in a.parts])
        lo, hi = v.min(axis=0), v.max(axis=0)
        np.testing.assert_allclose(0.5 * (lo + hi), 0.0, atol=1e-9)
        assert abs(0.5 * np.linalg.norm(hi - lo) - scale) < 1e-9
        # graspable by a Shadow Hand: not needle- or sheet-thin
        assert (hi - lo).min() > 0.2 * (hi - lo).max()


def _primitive_aabb(prim) -> tuple[np.ndarray, np.ndarray]:
    s = np.asarray(prim.size, dtype=float)
    half = {
        "box": lambda: s,
        "ellipsoid": lambda: s,
        "sphere": lambda: np.repeat(s[0], 3),
        "cylinder": lambda: np.array([s[0], s[0], s[1]]),
        "capsule": lambda: np.array([s[0], s[0], s[1] + s[0]]),
    }[prim.kind]()
    pos = np.asarray(prim.pos, dtype=float)
    return pos - half, pos + half


def _primitive_volume(prim) -> float:
    s = prim.size
    return {
        "box": lambda: 8 * np.prod(s),
        "ellipsoid": lambda: 4 / 3 * np.pi * np.prod(s),
        "sphere": lambda: 4 / 3 * np.pi * s[0] ** 3,
        "cylinder": lambda: 2 * np.pi * s[0] ** 2 * s[1],
        "capsule": lambda: 2 * np.pi * s[0] ** 2 * s[1] + 4 / 3 * np.pi * s[0] ** 3,
    }[prim.kind]()


def test_primitives_match_their_meshes(proc_set):
    n_checked = 0
    for a in proc_set.assets:
        kind = a.meta["kind"]
        for p in a.parts:
            if kind in MESH_SHAPES:
                assert p.primitive is None
                continue
            assert p.primitive is not None
            if kind in PRIMITIVE_SHAPES:
                assert p.primitive.kind == kind
            assert p.primitive.quat == (1.0, 0.0, 0.0, 0.0)
            lo, hi = _primitive_aabb(p.primitive)
            np.testing.assert_allclose(p.vertices.min(axis=0), lo, atol=1e-12)
            np.testing.assert_allclose(p.vertices.max(axis=0), hi, atol=1e-12)
            assert p.volume == pytest.approx(_primitive_volume(p.primitive), rel=5e-3)
            assert p.volume <= _primitive_volume(p.primitive) * (1 + 1e-12)  # inscribed
            n_checked += 1
    assert n_checked > 0


def test_multi_part_primitive_positions_scale_with_the_mesh(proc_set):
    small, big = proc_set.get("mallet_008", 0.06), proc_set.get("mallet_008", 0.12)
    head_s, head_b = small.parts[1].primitive, big.parts[1].primitive
    assert head_s.kind == "box" and head_s.pos[2] > 0
    np.testing.assert_allclose(np.array(head_b.pos), 2 * np.array(head_s.pos), atol=1e-12)
    np.testing.assert_allclose(np.array(head_b.size), 2 * np.array(head_s.size), atol=1e-12)
    np.testing.assert_allclose(small.parts[1].mesh.bounds.mean(axis=0), head_s.pos, atol=1e-12)


def test_parts_are_closed_and_convex(proc_set):
    for a in proc_set.assets:
        for p in a.parts:
            m = p.mesh
            assert m.is_watertight and m.is_winding_consistent and m.volume > 0
            assert dec.is_convex(m), a.scene_id


def test_mass_is_fixed_through_density(proc_set):
    """Known answers: a 4 x 6 x 8 cm box has volume 1.92e-4 m^3, so 0.1 kg needs 520.83 kg/m^3, and
    MuJoCo must then weigh it at 0.1 kg with the box inertia m (b^2 + c^2) / 12. A wrong volume
    (a non-watertight part, a double-counted part, a sign) changes the simulated mass."""
    from tests.shapes import box_asset

    box = box_asset((0.02, 0.03, 0.04))
    assert box.volume == pytest.approx(1.92e-4, rel=1e-12)
    assert box.density == pytest.approx(0.1 / 1.92e-4, rel=1e-12)
    spec = mujoco.MjSpec()
    add_object_body(spec, box)
    model = spec.compile()
    body = model.body("object").id
    assert model.body_mass[body] == pytest.approx(0.1, rel=1e-9)
    expected_inertia = 0.1 / 12 * np.array([0.06**2 + 0.08**2, 0.04**2 + 0.08**2, 0.04**2 + 0.06**2])
    np.testing.assert_allclose(np.sort(model.body_inertia[body]), np.sort(expected_inertia), rtol=1e-9)
    for a in proc_set.assets:
        assert a.mass == 0.1
    heavy = build_object_set(ObjectSetConfig(n_objects=2, mass=0.03, scales=(0.08,)))
    for a in heavy.assets:  # the configured mass reaches the simulator, not just the asset
        spec = mujoco.MjSpec()
        add_object_body(spec, a)
        model = spec.compile()
        assert model.body_mass[model.body("object").id] == pytest.approx(0.03, rel=0.02), a.scene_id


def test_every_asset_compiles_in_mujoco_with_mass_0_1(proc_set):
    for a in proc_set.assets:
        spec = mujoco.MjSpec()
        add_object_body(spec, a)
        model = spec.compile()
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object")
        assert model.body_mass[body] == pytest.approx(0.1, rel=0.02), a.scene_id
        assert model.ngeom == len(a.parts)


# ------------------------------------------------------------------------------ config


def test_config_rejects_unknown_keys_with_a_clear_error():
    with pytest.raises(ConfigError, match=r"unknown key 'n_object'.*allowed keys"):
        ObjectSetConfig.from_dict({"source": "procedural", "n_object": 3})
    with pytest.raises(ValueError):  # plain pydantic path
        ObjectSetConfig(n_object=3)
    with pytest.raises(ConfigError, match="mesh_dir"):
        ObjectSetConfig.from_dict({"source": "mesh_folder"})
    with pytest.raises(ConfigError, match="unknown kind"):
        ObjectSetConfig.from_dict({"kinds": ["box", "teapot"]})
    with pytest.raises(ConfigError, match="scales"):
        ObjectSetConfig.from_dict({"scales": [0.06, 0.0601]})
    cfg = ObjectSetConfig.from_dict({"kinds": ["box"], "scales": [0.1], "n_objects": 1})
    assert cfg.kinds == ("box",) and cfg.mass == 0.1
    assert config_mod._KINDS == ALL_KINDS


def test_exclude_leaves_objects_out_and_keeps_old_cache_keys():
    """``exclude`` drops whole objects (every scale), names an unknown id, and is left out of the dump
    while empty, so the cache keys of object sets written before the field existed do not change."""
    from ragrasp.objects.library import raw_objects

    cfg = ObjectSetConfig(n_objects=4, kinds=("box", "capsule"), scales=(0.06, 0.1))
    ids = [o.object_id for o in raw_objects(cfg)]
    assert "exclude" not in cfg.model_dump(mode="json") and "exclude" not in ObjectSetConfig().model_dump()
    cut = ObjectSetConfig(n_objects=4, kinds=("box", "capsule"), scales=(0.06, 0.1), exclude=(ids[1],))
    assert cut.model_dump(mode="json")["exclude"] == [ids[1]] and cut.model_dump() != cfg.model_dump()
    assert [o.object_id for o in raw_objects(cut)] == [i for i in ids if i != ids[1]]
    assert {a.object_id for a in build_object_set(cut).assets} == set(ids) - {ids[1]}
    with pytest.raises(ConfigError, match=r"objects.exclude: \['teapot_000'\] are not objects of this procedural set"):
        raw_objects(ObjectSetConfig(n_objects=4, kinds=("box", "capsule"), exclude=("teapot_000",)))


# ------------------------------------------------------------------------------ mesh folder


def _write_folder(root: Path) -> None:
    root.mkdir()
    (root / "sub").mkdir()
    trimesh.creation.box(extents=(1.0, 2.0, 3.0)).export(root / "good_box.obj")
    m = trimesh.creation.icosphere(subdivisions=2, radius=5.0)
    m.export(root / "good_sphere.stl")
    trimesh.creation.cylinder(radius=0.02, height=0.1, sections=24).export(root / "sub" / "good_cyl.ply")
    trimesh.creation.capsule(height=0.1, radius=0.03).export(root / "good_capsule.glb")
    (root / "empty.obj").write_text("")
    (root / "nan.obj").write_text("v nan nan nan\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 3\n")
    (root / "flat.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n")
    (root / "notes.txt").write_text("not a mesh")


def test_mesh_folder_good_load_bad_recorded(tmp_path):
    root = tmp_path / "meshes"
    _write_folder(root)
    s = build_object_set(ObjectSetConfig(source="mesh_folder", mesh_dir=root), cache_dir=tmp_path / "cache")
    rows = {(r["object_id"], r["scale"]): r for r in s.manifest.to_pylist()}
    assert s.manifest.num_rows == 7 * len(DEFAULT_SCALES)
    good = {"good_box", "good_sphere", "sub__good_cyl", "good_capsule"}
    assert set(s.object_ids) == good
    for oid in good:
        for scale in DEFAULT_SCALES:
            r = rows[(oid, scale)]
            assert r["status"] == "ok" and r["n_parts"] == 1 and r["path"].startswith(str(root))
            a = s.get(oid, scale)
            v = a.parts[0].vertices
            assert abs(0.5 * np.linalg.norm(v.max(0) - v.min(0)) - scale) < 1e-9
    np.testing.assert_allclose(
        sorted(s.get("good_box", 0.1).extents), np.array([1.0, 2.0, 3.0]) * 0.2 / np.sqrt(14), atol=1e-12
    )
    reasons = {oid: rows[(oid, 0.06)]["reason"] for oid in ("empty", "nan", "flat")}
    assert all(rows[(oid, 0.06)]["status"] == "bad" for oid in reasons)
    assert "empty" in reasons["empty"]
    assert "non-finite" in reasons["nan"]
    assert "zero volume" in reasons["flat"]
    with pytest.raises(UnknownObjectError, match="skipped as bad.*non-finite"):
        s.get("nan", 0.06)
    assert not (tmp_path / "cache").exists()  # nothing to decompose: nothing cached


def test_unreadable_file_is_an_object_error(tmp_path):
    p = tmp_path / "broken.glb"
    p.write_bytes(b"glTF\x02\x00\x00\x00garbage")
    with pytest.raises(ObjectError, match="broken.glb"):
        load_mesh_parts(p)
    with pytest.raises(ObjectError, match="unreadable"):
        load_mesh_parts(tmp_path / "missing.obj")


MULTI_OBJ = """# two convex groups: a tetrahedron (quads/slashes) and a unit box offset in x
v 0 0 0
v 1 0 0
v 0 1 0
v 0 0 1
o convex_0
f 1/1/1 3/2/1 2/3/1
f 1//1 2//1 4//1
f 1 4 3
f 2 3 4
o convex_1
v 2 0 0
v 3 0 0
v 3 1 0
v 2 1 0
v 2 0 1
v 3 0 1
v 3 1 1
v 2 1 1
f -8 -5 -6 -7
f -4 -3 -2 -1
f -8 -7 -3 -4
f -7 -6 -2 -3
f -6 -5 -1 -2
f -5 -8 -4 -1
"""


def test_obj_group_parser_splits_o_groups(tmp_path):
    groups = parse_obj_groups(MULTI_OBJ)
    assert [g[0] for g in groups] == ["convex_0", "convex_1"]
    (_, v0, f0), (_, v1, f1) = groups
    assert v0.shape == (4, 3) and f0.shape == (4, 3)
    assert v1.shape == (8, 3) and f1.shape == (12, 3)  # 6 quads fan-triangulated
    np.testing.assert_allclose(v1.min(axis=0), [2, 0, 0])
    assert f0.max() < 4 and f1.max() < 8
    path = tmp_path / "multi" / "two.obj"
    path.parent.mkdir()
    path.write_text(MULTI_OBJ)
    parts = load_mesh_parts(path)
    assert len(parts) == 2 and all(dec.is_convex(p.mesh) for p in parts)
    s = build_object_set(ObjectSetConfig(source="mesh_folder", mesh_dir=path.parent, scales=(0.1,)))
    a = s.get("two", 0.1)
    assert len(a.parts) == 2 and s.manifest.column("status").to_pylist() == ["ok"]
    assert a.extents.max() == pytest.approx(3 * 0.2 / np.sqrt(11))


# ------------------------------------------------------------------------------ manifest


def test_manifest_roundtrip_with_pyarrow(tmp_path, proc_set):
    path = write_manifest(proc_set.manifest, tmp_path / "out" / "manifest.parquet")
    assert [p.name for p in path.parent.iterdir()] == ["manifest.parquet"]  # no temp file left
    raw = pq.read_table(path)
    assert raw.schema.names == MANIFEST_SCHEMA.names
    assert raw.equals(proc_set.manifest)
    assert read_manifest(path).equals(proc_set.manifest)
    r = raw.slice(0, 1).to_pylist()[0]
    assert r["object_id"] == "box_000" and r["seed"] == 0 and r["status"] == "ok" and r["path"] == ""
    assert r["volume"] == pytest.approx(proc_set.assets[0].volume)


def test_unknown_id_message_lists_valid_ids(proc_set):
    with pytest.raises(UnknownObjectError) as ei:
        proc_set.get("teapot_007", 0.06)
    msg = str(ei.value)
    assert "teapot_007" in msg and "box_000" in msg and "cylinder_001" in msg
    assert isinstance(ei.value, KeyError)
    with pytest.raises(UnknownObjectError, match=r"no scale 0\.09.*0\.06"):
        proc_set.get("box_000", 0.09)


# ------------------------------------------------------------------------------ decomposition


def _ring() -> RawPart:
    m = trimesh.creation.annulus(r_min=0.5, r_max=1.0, height=0.5, sections=12)
    assert m.is_watertight and not dec.is_convex(m)
    return RawPart(m.vertices, m.faces)


def test_hull_fallback_without_coacd(monkeypatch, tmp_path):
    monkeypatch.setattr(dec, "coacd_available", lambda: False)
    d = dec.decompose(_ring(), cache_dir=tmp_path)
    assert d.status == "ok_hull_approx" and len(d.parts) == 1 and dec.is_convex(d.parts[0].mesh)
    assert dec.decompose(_ring(), method="hull").status == "ok_hull_approx"
    with pytest.raises(ConfigError, match="coacd"):
        dec.decompose(_ring(), method="coacd")
    # through the library: status and reason land in the manifest
    root = tmp_path / "ring"
    root.mkdir()
    trimesh.Trimesh(_ring().vertices, _ring().faces).export(root / "ring.stl")
    s = build_object_set(ObjectSetConfig(source="mesh_folder", mesh_dir=root, scales=(0.08,)), cache_dir=tmp_path)
    row = s.manifest.to_pylist()[0]
    assert row["status"] == "ok_hull_approx" and "convex hull" in row["reason"] and row["n_parts"] == 1
    assert not list(tmp_path.glob("*.npz"))


def test_convex_and_primitive_parts_skip_decomposition(tmp_path):
    box = trimesh.creation.box()
    d = dec.decompose(RawPart(box.vertices, box.faces), method="coacd" if dec.coacd_available() else "auto")
    assert d.status == "ok" and not d.cache_hit


def test_coacd_result_is_cached(tmp_path):
    pytest.importorskip("coacd")
    cache = tmp_path / "cache"
    first = dec.decompose(_ring(), cache_dir=cache)
    assert first.status == "ok_coacd" and not first.cache_hit and len(first.parts) >= 2
    assert all(dec.is_convex(p.mesh) for p in first.parts)
    files = list(cache.iterdir())
    assert len(files) == 1 and files[0].suffix == ".npz"  # no temp file left
    second = dec.decompose(_ring(), cache_dir=cache)
    assert second.cache_hit and second.status == "ok_coacd"
    assert all(np.array_equal(p.vertices, q.vertices) for p, q in zip(first.parts, second.parts))
    other = dec.decompose(_ring(), cache_dir=cache, params=dec.CoacdParams(max_convex_hull=4))
    assert not other.cache_hit and len(list(cache.iterdir())) == 2
    files[0].write_bytes(b"corrupt")  # a broken cache entry is recomputed, not fatal
    assert not dec.decompose(_ring(), cache_dir=cache).cache_hit


# ------------------------------------------------------------------------------ pybullet


def test_pybullet_random_urdfs():
    pytest.importorskip("pybullet")
    from ragrasp.objects.pybullet_set import URDF_SCALE, load_random_urdf, random_urdfs_dir

    root = random_urdfs_dir()
    with pytest.raises(ObjectError, match="non-finite"):
        load_random_urdf(root / "168" / "168.obj")
    parts = load_random_urdf(root / "000" / "000.obj")
    n_groups = (root / "000" / "000.obj").read_text().count("\no convex_") + 1
    assert len(parts) == n_groups > 1
    raw_extent = np.ptp(np.concatenate([p.vertices for p in parts]), axis=0).max()
    assert 0.008 < raw_extent < 0.25  # metres after URDF_SCALE
    assert URDF_SCALE == 0.015
    s = build_object_set(ObjectSetConfig(source="pybullet_random_urdfs", limit=3, scales=(0.06, 0.1)))
    assert s.object_ids == ["random_urdf_000", "random_urdf_001", "random_urdf_002"]
    assert set(s.manifest.column("status").to_pylist()) == {"ok"}
    a = s.get("random_urdf_000", 0.1)
    assert len(a.parts) == n_groups and all(p.primitive is None for p in a.parts)
    spec = mujoco.MjSpec()
    add_object_body(spec, a)
    model = spec.compile()
    assert model.body_mass[1] == pytest.approx(0.1, rel=0.02)


def test_no_prefect_in_objects():
    pkg = Path(__file__).resolve().parents[1] / "ragrasp" / "objects"
    for f in pkg.glob("*.py"):
        assert "prefect" not in f.read_text().lower(), f
