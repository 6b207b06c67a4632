"""Ground truth for the judge: hand-made grasps whose verdicts are known."""

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from ragrasp.errors import GraspRecordError, UnknownObjectError
from ragrasp.hand.constants import JOINT_NAMES
from ragrasp.sim.evaluator import evaluate_grasp_set, lookup_from
from ragrasp.sim.grasp_set import GraspSet, load_grasp_set, save_grasp_set
from ragrasp.sim.metrics import aggregate, diversity, per_scene
from ragrasp.sim.protocol import EvalProtocol
from ragrasp.sim.rollout import simulate_grasp
from ragrasp.sim.scene import GraspScene
from tests.shapes import box_asset, cylinder_asset

FIXTURE_DIR = Path(__file__).parent / "fixtures"
FIXTURES = json.loads((FIXTURE_DIR / "ground_truth_grasps.json").read_text())
#: One cube grasp per force direction that holds the earlier trials and fails that one
#: (tests/fixtures/make_force_failures.py explains how they were found and regenerates them).
FORCE_FAILURES = json.loads((FIXTURE_DIR / "force_failures.json").read_text())["grasps"]
AXES = ("-x", "+x", "-y", "+y", "-z", "+z")
CUBE, CYLINDER = box_asset(), cylinder_asset()
LOOKUP = lookup_from([CUBE, CYLINDER])


def fixture(name):
    g = FIXTURES[name]
    return np.array(g["pregrasp"]), np.array(g["grasp"]), np.array(g["squeeze"])


def one(asset, pre, grasp, squeeze, rid="g"):
    return GraspSet([asset.object_id], [asset.scale], pre[None], grasp[None], squeeze[None], [rid])


def open_hand(pose):
    out = pose.copy()
    out[7:] = 0.0
    out[7 + JOINT_NAMES.index("THJ4")] = 1.0
    return out


@pytest.mark.parametrize("name, asset", [("cube_power", CUBE), ("cylinder_power", CYLINDER)])
def test_power_grasps_pass(name, asset):
    pre, grasp, squeeze = fixture(name)
    out = simulate_grasp(GraspScene.build(asset), pre, grasp, squeeze)
    assert out.success, out
    assert out.steps == 200 + 6 * 500
    assert out.max_delta_pos < 0.05


def test_hand_far_away_fails():
    pre, grasp, squeeze = (p.copy() for p in fixture("cube_power"))
    for p in (pre, grasp, squeeze):
        p[:3] += [0.5, 0.0, 0.0]
    out = simulate_grasp(GraspScene.build(CUBE), pre, grasp, squeeze)
    assert not out.success and out.fail_stage == "force:-x"
    assert out.delta_pos >= 0.05  # the free object drifts under the force alone


def test_hand_deep_inside_object_fails_penetration_gate():
    pre, grasp, squeeze = fixture("cube_power")
    inside = pre.copy()
    inside[:7] = [-0.011, 0.0, -0.038, 1.0, 0.0, 0.0, 0.0]  # palm box C_palm0 centred in the cube
    out = simulate_grasp(GraspScene.build(CUBE), inside, grasp, squeeze)
    assert not out.success and out.fail_stage == "penetration" and out.steps == 0


def test_open_fingers_fail():
    pre, grasp, _ = fixture("cube_power")
    opened = open_hand(grasp)
    out = simulate_grasp(GraspScene.build(CUBE), open_hand(pre), opened, opened)
    assert not out.success and out.fail_stage.startswith("force:")


def test_branching_equals_naive_rerun():
    pre, grasp, squeeze = fixture("cylinder_power")
    scene = GraspScene.build(CYLINDER)
    fast = simulate_grasp(scene, pre, grasp, squeeze)
    naive = simulate_grasp(scene, pre, grasp, squeeze, branching=False)
    assert (fast.success, fast.fail_stage, fast.delta_pos, fast.delta_angle) == (
        naive.success, naive.fail_stage, naive.delta_pos, naive.delta_angle)  # fmt: skip
    assert naive.steps == 6 * 700 and fast.steps == 3200


def test_branching_equals_naive_for_grasps_failing_at_each_direction():
    """Trial k of the branched rollout starts from the restored squeezed state, the naive one from a
    fresh approach: only a grasp that holds trials 0..k-1 and fails trial k compares the two for
    trial k. The verdict, fail stage and displacements must be bit-identical for every k."""
    gs = GraspSet.concatenate([
        one(CUBE, *(np.array(FORCE_FAILURES[a][key]) for key in ("pregrasp", "grasp", "squeeze")), rid=a) for a in AXES
    ])  # fmt: skip
    fast = evaluate_grasp_set(gs, LOOKUP, workers=1).to_pylist()
    naive = evaluate_grasp_set(gs, LOOKUP, workers=1, branching=False).to_pylist()
    p = EvalProtocol()
    for k, (axis, f, n) in enumerate(zip(AXES, fast, naive)):
        assert f["fail_stage"] == f"force:{axis}", f"fixture {axis} no longer fails there: regenerate it ({f})"
        assert not f["success"] and not (f["delta_pos"] < p.max_displacement and f["delta_angle"] < p.max_rotation_deg)
        for key in ("success", "fail_stage", "delta_pos", "delta_angle", "max_delta_pos"):
            assert f[key] == n[key], (axis, key, f[key], n[key])
        # trials 0..k-1 ran all their checks, trial k stopped after c of them; naive re-ran k approaches
        checks = (f["steps"] - p.approach_steps - k * p.hold_steps) / p.steps_per_check
        assert checks == int(checks) and 1 <= checks <= p.hold_checks, (axis, f["steps"])
        assert n["steps"] == f["steps"] + k * p.approach_steps, axis


def ground_truth_set():
    sets = []
    for name, asset in (("cube_power", CUBE), ("cylinder_power", CYLINDER)):
        pre, grasp, squeeze = fixture(name)
        sets.append(one(asset, pre, grasp, squeeze, rid=name))
        sets.append(one(asset, open_hand(pre), open_hand(grasp), open_hand(grasp), rid=f"{name}_open"))
    return GraspSet.concatenate(sets)


def test_evaluate_set_is_deterministic_and_parallel_matches_serial(tmp_path):
    gs = ground_truth_set()
    serial = evaluate_grasp_set(gs, LOOKUP, workers=1)
    parallel = evaluate_grasp_set(gs, LOOKUP, workers=2)
    assert serial.column("success").to_pylist() == [True, False, True, False]
    assert serial.drop_columns([]).equals(parallel)
    agg = aggregate(serial)
    assert agg["gsr"] == 0.5 and agg["osr"] == 1.0 and agg["n_scenes"] == 2
    for key in ("mean_pd", "mean_spd", "mean_contact_num", "mean_cdc", "diversity"):
        assert np.isfinite(agg[key])
    scenes = per_scene(serial)
    assert scenes.column("n_success").to_pylist() == [1, 1]
    path = tmp_path / "results.parquet"
    pq.write_table(serial, path)
    back = pq.read_table(path)  # readable with pyarrow alone
    assert back.column("record_id").to_pylist() == ["cube_power", "cube_power_open", "cylinder_power", "cylinder_power_open"]


def test_contact_metrics_of_a_power_grasp_are_plausible():
    gs = ground_truth_set().subset(np.array([0]))
    row = evaluate_grasp_set(gs, LOOKUP, workers=1).to_pylist()[0]
    assert row["contact_num"] >= 3
    assert 0.0 <= row["pd"] < 0.01 and row["spd"] >= 0.0
    assert row["contact_dist"] < 0.005


def test_unknown_object_names_the_record():
    pre, grasp, squeeze = fixture("cube_power")
    gs = GraspSet(["mystery"], [0.05], pre[None], grasp[None], squeeze[None], ["rec-7"])
    with pytest.raises(UnknownObjectError, match="rec-7.*mystery"):
        evaluate_grasp_set(gs, LOOKUP, workers=1)


def test_bad_records_give_clear_errors(tmp_path):
    pre, grasp, squeeze = fixture("cube_power")
    bad = grasp.copy()
    bad[10] = np.nan
    with pytest.raises(GraspRecordError, match=r"field 'grasp': record 1 .*r1.*joint FFJ0"):
        GraspSet(["cube"] * 2, [CUBE.scale] * 2, np.stack([pre, pre]), np.stack([grasp, bad]),
                 np.stack([squeeze, squeeze]), ["r0", "r1"])  # fmt: skip
    with pytest.raises(GraspRecordError, match="shape"):
        GraspSet(["cube"], [CUBE.scale], pre[None, :28], grasp[None], squeeze[None])
    np.savez(tmp_path / "missing.npz", object_id=np.array(["cube"]), scale=np.array([0.04]))
    with pytest.raises(GraspRecordError, match="missing.npz.*missing key"):
        load_grasp_set(tmp_path / "missing.npz")


def test_grasp_file_round_trip(tmp_path):
    gs = ground_truth_set()
    for suffix in (".parquet", ".npz"):
        path = save_grasp_set(gs, tmp_path / f"g{suffix}")
        back = load_grasp_set(path)
        assert np.array_equal(back.grasp, gs.grasp) and list(back.record_ids) == list(gs.record_ids)


def test_protocol_numbers_and_hash():
    p = EvalProtocol()
    assert (p.timestep, p.impratio, p.noslip_iterations, p.approach_steps, p.hold_steps) == (0.004, 10, 2, 200, 500)
    assert p.version_hash() != EvalProtocol(max_rotation_deg=10).version_hash()
    with pytest.raises(ValueError):
        EvalProtocol(unknown_key=1)


def test_diversity_is_lower_for_spread_out_grasps():
    rng = np.random.default_rng(0)
    base = np.zeros((50, 29))
    base[:, 3] = 1.0
    line = base.copy()
    line[:, 7] = rng.normal(size=50)  # all variance on one joint -> D = 1
    spread = base.copy()
    spread[:, 7:] = rng.normal(size=(50, 22))
    assert diversity(line)[0] == pytest.approx(1.0)
    assert diversity(spread)[0] < 0.2


def test_two_threads_evaluate_the_same_scene_like_one():
    """Thread-pool task runners evaluate in threads of one process: each thread must get its own
    compiled scene (one MjData stepped by two threads crashes MuJoCo) and identical verdicts."""
    from concurrent.futures import ThreadPoolExecutor

    pre, grasp, squeeze = fixture("cube_power")
    n = 3
    gs = GraspSet([CUBE.object_id] * n, [CUBE.scale] * n, np.repeat(pre[None], n, 0), np.repeat(grasp[None], n, 0),
                  np.repeat(squeeze[None], n, 0), [f"g{i}" for i in range(n)])  # fmt: skip
    serial = evaluate_grasp_set(gs, LOOKUP, workers=1)
    with ThreadPoolExecutor(2) as pool:
        both = list(pool.map(lambda _: evaluate_grasp_set(gs, LOOKUP, workers=1), range(2)))
    for t in both:
        assert t.column("success").to_pylist() == serial.column("success").to_pylist()
        np.testing.assert_array_equal(t.column("delta_pos").to_numpy(), serial.column("delta_pos").to_numpy())


def test_bench_mixed_set_is_seeded_noise_on_heuristic_grasps():
    """The evaluator benchmark's mixed set: reproducible from its seed, one wrist shift per grasp
    (pre-grasp, grasp and squeeze move together), legal joints, and different seeds differ."""
    from types import SimpleNamespace

    from ragrasp.bench.evaluator import mixed_grasps
    from ragrasp.hand.limits import joint_limits
    from ragrasp.synthesis.heuristic import power_grasps

    objects = SimpleNamespace(assets=[CUBE])
    a, b, c = mixed_grasps(4, 0, objects), mixed_grasps(4, 0, objects), mixed_grasps(4, 1, objects)
    for key in ("pregrasp", "grasp", "squeeze"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    assert not np.array_equal(a.grasp, c.grasp)
    clean = power_grasps(CUBE, 4, seed=99)
    shift = a.grasp[:, :3] - clean.grasp[:, :3]
    assert np.all(np.abs(shift) > 0)
    np.testing.assert_allclose(a.pregrasp[:, :3] - clean.pregrasp[:, :3], shift, atol=1e-15)
    np.testing.assert_allclose(a.squeeze[:, :3] - clean.squeeze[:, :3], shift, atol=1e-15)
    lo, hi = joint_limits()
    assert np.all((a.grasp[:, 7:] >= lo) & (a.grasp[:, 7:] <= hi) & (a.squeeze[:, 7:] >= lo) & (a.squeeze[:, 7:] <= hi))
