"""Mixed object sources, the test object set's disjointness, the GAI row names and the test ledger."""


import pytest

from ragrasp.config import load_profile
from ragrasp.errors import ConfigError
from ragrasp.objects.config import ObjectSetConfig
from ragrasp.objects.ids import object_ids, disjointness_problem
from ragrasp.objects.library import build_object_set, raw_objects

LEGACY_KEYS = {"source", "n_objects", "seed", "kinds", "scales", "mesh_dir", "limit", "mass", "decomposition", "coacd",
               "decomposition_cache"}  # fmt: skip


def _profile(tmp_path, text: str):
    path = tmp_path / "p.yaml"
    path.write_text(f"name: t\nstorage_root: {tmp_path / 'storage'}\n" + text)
    return load_profile(path)


def test_single_source_dump_keeps_the_cache_keys_of_existing_runs():
    """The dump keys every object cache: a single-source set must dump exactly the keys it had."""
    for name in ("tiny", "demo", "gai", "full"):
        assert set(load_profile(name).objects.model_dump(mode="json")) == LEGACY_KEYS, name


def test_sources_give_unique_ids_in_order_and_refuse_a_collision_naming_both():
    cfg = ObjectSetConfig.from_dict({"scales": [0.06], "sources": [
        {"source": "procedural", "n_objects": 2, "kinds": ["box", "sphere"]},
        {"source": "procedural", "n_objects": 2, "seed": 3, "kinds": ["box", "sphere"], "id_prefix": "b_"}]})  # fmt: skip
    assert [o.object_id for o in raw_objects(cfg)] == object_ids(cfg) == ["box_000", "sphere_001", "b_box_000", "b_sphere_001"]
    dump = cfg.model_dump(mode="json")
    assert "sources" in dump and "n_objects" not in dump  # the unused top-level keys describe nothing
    with pytest.raises(ConfigError, match=r"source 2 \(procedural seed 3\) and source 1 \(procedural seed 0\).*'box_000'"):
        ObjectSetConfig.from_dict({"sources": [{"source": "procedural", "n_objects": 1, "kinds": ["box"]},
                                               {"source": "procedural", "n_objects": 1, "seed": 3, "kinds": ["box"]}]})  # fmt: skip
    with pytest.raises(ConfigError, match="inside each entry of 'sources'"):
        ObjectSetConfig.from_dict({"n_objects": 3, "sources": [{"source": "procedural"}]})


def test_mesh_folder_ids_collide_at_build_time(tmp_path):
    """Mesh-folder ids need the listing, so they are checked when the set is built: same error."""
    import trimesh

    (tmp_path / "m").mkdir()
    trimesh.creation.box().export(tmp_path / "m" / "box_000.stl")
    cfg = ObjectSetConfig.from_dict({"scales": [0.06], "sources": [{"source": "procedural", "n_objects": 1, "kinds": ["box"]},
                                                                   {"source": "mesh_folder", "mesh_dir": str(tmp_path / "m")}]})  # fmt: skip
    with pytest.raises(ConfigError, match=r"source 2 \(mesh_folder .*\) and source 1 .*'box_000'"):
        list(raw_objects(cfg))


def test_demo_mixed_builds_procedural_and_random_urdf_objects(tmp_path):
    prof = load_profile("demo_mixed")
    ids = object_ids(prof.objects)
    assert len(ids) == len(set(ids)) == 52  # 27 procedural slots yield their sphere once: 25 + 27 blobs
    assert sum(i.startswith("random_urdf_") for i in ids) == 27
    small = prof.objects.model_copy(update={"sources": tuple(s.model_copy(update={"n_objects": 2, "limit": 2})
                                                             for s in prof.objects.sources)})  # fmt: skip
    objs = build_object_set(small, cache_dir=tmp_path)
    assert objs.object_ids == ["box_000", "cylinder_001", "random_urdf_000", "random_urdf_001"]
    assert {a.source for a in objs} == {"procedural", "pybullet_random_urdfs"} and len(objs) == 8


def test_a_test_set_sharing_an_id_or_an_origin_with_the_run_is_refused_at_load(tmp_path):
    run = "objects: {source: procedural, n_objects: 3, kinds: [box, sphere], scales: [0.06]}\n"
    with pytest.raises(ConfigError, match=r"test_objects: 3 object id\(s\) are also objects of the run"):
        _profile(tmp_path, run + "test_objects: {source: procedural, n_objects: 3, seed: 1, kinds: [box, sphere]}\n")
    # renaming is not enough: the same seed makes the same shapes
    with pytest.raises(ConfigError, match=r"'t_box_000' is the run's 'box_000'"):
        _profile(tmp_path, run + "test_objects: {source: procedural, n_objects: 3, kinds: [box, sphere], id_prefix: t_}\n")
    with pytest.raises(ConfigError, match=r"2 test object\(s\) are run objects under another id .*'t_random_urdf_000' is the run's 'random_urdf_000'"):
        _profile(tmp_path, "objects: {source: pybullet_random_urdfs, limit: 4}\n"
                           "test_objects: {source: pybullet_random_urdfs, limit: 2, id_prefix: t_}\n")
    # another seed is not enough for a sphere: normalised, every sphere is one shape (issue #32)
    with pytest.raises(ConfigError, match=r"'test_s1_sphere_001' has the normalised shape of run object 'sphere_001'"):
        _profile(tmp_path, run + "test_objects: {source: procedural, n_objects: 3, seed: 1, kinds: [box, sphere], "
                                 "id_prefix: test_s1_}\n")  # fmt: skip
    ok = _profile(tmp_path, run + "test_objects: {source: procedural, n_objects: 3, seed: 1, kinds: [box, sphere], "
                                  "id_prefix: test_s1_, exclude: [test_s1_sphere_001]}\n")  # fmt: skip
    assert object_ids(ok.test_objects) == ["test_s1_box_000", "test_s1_box_002"]


def test_builtin_test_sets_are_disjoint_and_their_real_meshes_load(tmp_path):
    for name in ("tiny", "demo", "demo_mixed"):
        prof = load_profile(name)
        assert prof.test_objects is not None, name
        assert disjointness_problem(prof.objects, prof.test_objects) is None
        assert not set(object_ids(prof.test_objects)) & set(object_ids(prof.objects))
    demo = load_profile("demo").test_objects
    real = demo.sources[1].model_copy(update={"id_prefix": "x_"})
    objs = build_object_set(ObjectSetConfig(sources=(real,), scales=(0.08,), decomposition="hull"), cache_dir=tmp_path)
    assert not objs.bad and objs.object_ids == ["x_bunny", "x_duck_vhacd", "x_objects__mug_col", "x_teddy2_VHACD_CHs",
                                                "x_soccerball"]  # fmt: skip


def test_gai_rows_are_named_by_their_setting():
    from ragrasp.gai.ablation import GAI, PAPER_GAI, row_labels

    labels = row_labels(load_profile("demo").stage3, 100)
    assert labels[GAI] == "GAI (3 retrieved + jittered fill, σ 0.25)"
    assert labels[PAPER_GAI].startswith("GAI (100 retrieved, random fill)")


def _entry(h="abc", n=1.0):
    return {"test_set_hash": h, "figures": {"gai_gsr": n}}


def test_ledger_appends_one_line_per_read_and_counts_reads_per_test_set(tmp_path):
    from ragrasp.testset.read import append_ledger, ledger_lines

    path = tmp_path / "d" / "ledger.jsonl"
    assert append_ledger(path, _entry()) == 1
    assert append_ledger(path, _entry(n=2.0)) == 2
    assert append_ledger(path, _entry("other")) == 1
    lines = ledger_lines(path)
    assert [e["figures"]["n_test_reads"] for e in lines] == [1, 2, 1]
    assert [e["figures"]["gai_gsr"] for e in lines] == [1.0, 2.0, 1.0]  # earlier lines kept as they were
    assert list(path.parent.iterdir()) == [path]  # no temporary left behind


def test_bench_test_refuses_bad_input_before_any_work(tmp_path, capsys):
    from ragrasp.testset.read import main

    bad = tmp_path / "ledger.jsonl"
    bad.write_text('{"ok": 1}\nnot json\n')
    prof = tmp_path / "p.yaml"
    prof.write_text(f"name: t\nstorage_root: {tmp_path / 's'}\nobjects: {{n_objects: 2}}\n"
                    "test_objects: {n_objects: 2, seed: 1, id_prefix: test_s1_}\n")  # fmt: skip
    assert main(["--profile", str(prof), "--ledger", str(bad)]) == 2
    assert "no finished run" in capsys.readouterr().err
    (tmp_path / "s" / "runs" / "t" / "gai").mkdir(parents=True)
    (tmp_path / "s" / "runs" / "t" / "gai" / "table4.parquet").write_bytes(b"")
    assert main(["--profile", str(prof), "--ledger", str(bad)]) == 2
    assert "line 2 is not JSON" in capsys.readouterr().err
    assert bad.read_text() == '{"ok": 1}\nnot json\n'  # untouched
    none = tmp_path / "n.yaml"
    none.write_text(f"name: t\nstorage_root: {tmp_path / 's'}\n")
    assert main(["--profile", str(none), "--ledger", str(tmp_path / "x.jsonl")]) == 2
    assert "defines no test_objects" in capsys.readouterr().err
    assert not (tmp_path / "x.jsonl").exists()
