"""Disjoint by shape (issue #32 item 3): the twin distance, the one-sphere rule and the refusals.

Why these checks: names and origins told the demo's test spheres from its training spheres, yet a
normalised sphere has no parameter left, so `test_s1_sphere_002` / `_011` were seed-0 training spheres
to 1e-17. Each test below fails if a twin slips through (or if distinct shapes are called twins)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ragrasp.config import load_profile
from ragrasp.errors import ConfigError
from ragrasp.objects.normalize import RawObject, RawPart
from ragrasp.objects.procedural import procedural_object, procedural_objects
from ragrasp.objects.twins import TWIN_DISTANCE, find_twins, shape_distance, signature, twin_problem


def _raw(oid: str, v: np.ndarray, f: np.ndarray) -> RawObject:
    return RawObject(object_id=oid, source="test", parts=(RawPart(v, f),))


def test_identical_shapes_score_zero_at_any_size_and_turned_on_their_side():
    box = procedural_object(0, 0, "box")
    v, f = box.parts[0].vertices, box.parts[0].faces
    a = signature(box)
    assert shape_distance(a, signature(_raw("big", 7.0 * v + 3.0, f))) < 1e-9  # normalisation removes size, place
    turned = v @ np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]).T  # 90° about z: axes swap
    assert shape_distance(a, signature(_raw("turned", turned, f))) < 1e-9


def test_distinct_shapes_score_above_the_threshold_and_near_ones_below():
    box, cyl = procedural_object(0, 0, "box"), procedural_object(1, 0, "cylinder")
    assert shape_distance(signature(box), signature(cyl)) > TWIN_DISTANCE
    # a box 1 % longer along one axis: one shape to a hand (well under the threshold, far above 0)
    v, f = box.parts[0].vertices, box.parts[0].faces
    d = shape_distance(signature(box), signature(_raw("stretched", v * [1.01, 1.0, 1.0], f)))
    assert 1e-5 < d < TWIN_DISTANCE


def test_a_source_yields_a_sphere_once():
    ids = [o.object_id for o in procedural_objects(20, 0)]
    assert [i for i in ids if i.startswith("sphere")] == ["sphere_002"] and len(ids) == 19


def test_the_seed1_spheres_of_the_old_demo_test_set_are_twins_of_seed0_training_spheres():
    """The two spheres the issue found, drawn as the old demo drew them (seed 1, slots 2 and 11), are
    measured twins of seed-0 training spheres; the demo's other seed-1 shapes near training ones too."""
    train = [procedural_object(i, 0, "sphere") for i in (2, 11, 20)] + [procedural_object(i, 0, "box") for i in (0, 9)]
    test = [replace(procedural_object(i, 1, "sphere"), object_id=f"test_s1_sphere_{i:03d}") for i in (2, 11)]
    test.append(replace(procedural_object(0, 1, "box"), object_id="test_s1_box_000"))
    twins = find_twins([signature(o) for o in test], [signature(o) for o in train])
    assert [t.test_id for t in twins] == ["test_s1_sphere_002", "test_s1_sphere_011"]
    assert all(t.run_id.startswith("sphere_") and t.distance < 1e-12 for t in twins)
    msg = twin_problem(train, test)
    assert "'test_s1_sphere_002' has the normalised shape of run object 'sphere_" in msg and "2 test objects" in msg


def test_old_demo_test_set_is_refused_at_profile_load_naming_both_spheres(tmp_path):
    """Today's demo YAML before the fix (its test set as it was): profile load refuses it, with no mesh."""
    path = tmp_path / "old_demo.yaml"
    path.write_text(f"name: old_demo\nstorage_root: {tmp_path / 's'}\n"
                    "objects: {source: procedural, n_objects: 54, seed: 0, scales: [0.06, 0.10]}\n"
                    "test_objects:\n  scales: [0.06, 0.10]\n  sources:\n"
                    "    - {source: procedural, n_objects: 18, seed: 1, id_prefix: test_s1_}\n")  # fmt: skip
    with pytest.raises(ConfigError, match=r"'test_s1_sphere_002' has the normalised shape of run object 'sphere_002' "
                                          r"\(shape distance 0"):  # fmt: skip
        load_profile(path)


def test_builtin_profiles_load_and_their_test_sets_have_no_sphere_twin():
    for name in ("tiny", "tiny_import", "demo", "demo_mixed"):
        prof = load_profile(name)
        from ragrasp.objects.ids import object_ids

        assert not [i for i in object_ids(prof.test_objects, files_too=False) if "sphere" in i], name


def test_bench_test_refuses_a_measured_twin_before_any_work(tmp_path, capsys):
    """A test mesh that is a run shape under another name and file (a box exported at another size) gets
    past ids and origins; bench.test measures it, exits 2 naming both objects and the distance."""
    import trimesh

    from ragrasp.testset.read import main

    box = procedural_object(0, 0, "box")
    (tmp_path / "m").mkdir()
    trimesh.Trimesh(box.parts[0].vertices * 0.05, box.parts[0].faces).export(tmp_path / "m" / "carton.obj")
    prof = tmp_path / "p.yaml"
    prof.write_text(f"name: t\nstorage_root: {tmp_path / 's'}\nobjects: {{n_objects: 2, kinds: [box, cylinder]}}\n"
                    f"test_objects: {{source: mesh_folder, mesh_dir: {tmp_path / 'm'}, id_prefix: test_}}\n")  # fmt: skip
    (tmp_path / "s" / "runs" / "t" / "gai").mkdir(parents=True)
    (tmp_path / "s" / "runs" / "t" / "gai" / "table4.parquet").write_bytes(b"")
    ledger = tmp_path / "ledger.jsonl"
    assert main(["--profile", str(prof), "--ledger", str(ledger)]) == 2
    err = capsys.readouterr().err
    assert "'test_carton' has the normalised shape of run object 'box_000' (shape distance" in err
    assert len(err.strip().splitlines()) == 1 and not ledger.exists()
