"""Issue #23's data engine: the per-type stage funnel and the BLAS-thread setting of Stage 0.

The speed change must not change any verdict: a fixed set of scenes gives the same validated grasps,
the same evaluator verdicts for the same evaluated grasps and the same rejection rows bit for bit,
whether BLAS runs on the process default, on two threads or on one.
"""

import numpy as np
import pytest
import trimesh

from ragrasp.objects.asset import ConvexPart, ObjectAsset
from ragrasp.synthesis.config import SynthesisConfig
from ragrasp.synthesis.funnel import funnel, funnel_markdown
from ragrasp.synthesis.ledger import Ledger
from ragrasp.synthesis.synthesizer import STAGES, synthesize_scene
from tests.shapes import box_asset


def _egg() -> ObjectAsset:
    """A convex mesh part without a primitive (1280 faces, binned to 512 planes): the SDF path whose
    plane products go through BLAS, like the procedural superquadrics and rounded boxes."""
    mesh = trimesh.creation.icosphere(3, 1.0)
    mesh.vertices *= (0.03, 0.024, 0.04)
    return ObjectAsset("egg", "test", 0.04, (ConvexPart(mesh.vertices, mesh.faces, None),))


SCENES = {"egg": (_egg(), (8, 26), 3), "cube": (box_asset((0.035, 0.035, 0.035), "cube70"), (8, 24), 3)}
# two BLAS threads (the default of a 2-core machine, i.e. the pre-#23 path there; explicit, so the
# test compares two thread counts even where OMP_NUM_THREADS=1 is set) against the new default, one
THREADS = (2, 1)


@pytest.fixture(scope="module")
def runs():
    out = {}
    for name, (asset, types, n) in SCENES.items():
        out[name] = {t: synthesize_scene(asset, types=types, n_inits=n, seed=0, config=SynthesisConfig(blas_threads=t))
                     for t in THREADS}  # fmt: skip
    return out


@pytest.mark.parametrize("name", list(SCENES))
def test_blas_threads_change_no_grasp_verdict_or_rejection(runs, name):
    ref = runs[name][THREADS[0]]
    assert ref.evaluated is not None and len(ref.evaluated) > 0, ref.passed  # the evaluator was reached
    for threads in THREADS[1:]:
        res = runs[name][threads]
        assert np.array_equal(res.type_ids, ref.type_ids)
        assert res.variants.tolist() == ref.variants.tolist()
        for key in ("pregrasp", "grasp", "squeeze"):
            assert np.array_equal(getattr(res.grasps, key), getattr(ref.grasps, key)), (threads, key)
            assert np.array_equal(getattr(res.evaluated, key), getattr(ref.evaluated, key)), (threads, key)
        # the same evaluated grasps get the same verdicts and metrics
        assert res.evaluated_metrics.drop_columns(["grasp"]).equals(ref.evaluated_metrics.drop_columns(["grasp"]))
        assert res.rejections.equals(ref.rejections)
        assert res.passed == ref.passed and res.also_satisfies == ref.also_satisfies


def test_type_seconds_add_up_to_the_stage_seconds(runs):
    res = runs["egg"][THREADS[-1]]
    assert set(res.type_seconds) == set(res.attempts)
    for stage in STAGES:
        pooled = sum(per[stage] for per in res.type_seconds.values())
        assert pooled == pytest.approx(res.seconds[stage], rel=1e-9, abs=1e-12), stage
    assert res.seconds["evaluator"] > 0
    # the evaluator's time goes to the types whose attempts it simulated, in step proportion
    steps = dict.fromkeys(res.attempts, 0)
    for t, n in zip(res.evaluated_types.tolist(), res.evaluated_metrics.column("steps").to_pylist()):
        steps[t] += n
    for t, n in steps.items():
        share = res.type_seconds[t]["evaluator"] / res.seconds["evaluator"]
        assert share == pytest.approx(n / sum(steps.values()), abs=1e-9)


def test_ledger_shares_a_batched_stage_by_weight_and_keeps_timed_types():
    led = Ledger("s", ("fit", "evaluator"))
    led.open_type(1, 2)
    led.open_type(8, 2)
    with led.timed("fit", 8):
        sum(range(1000))
    assert led.type_seconds[8]["fit"] == led.seconds["fit"] > 0 and led.type_seconds[1]["fit"] == 0
    led.seconds["evaluator"] = 3.0
    led.share("evaluator", {1: 1.0, 8: 2.0})
    assert led.type_seconds[1]["evaluator"] == pytest.approx(1.0)
    assert led.type_seconds[8]["evaluator"] == pytest.approx(2.0)
    led.share("evaluator", {1: 0.0})  # nothing left open, zero weights: nothing moves
    assert led.type_seconds[1]["evaluator"] == pytest.approx(1.0)
    with pytest.raises(KeyError, match="type 3 was not opened"):
        led.share("evaluator", {3: 1.0})


def test_funnel_counts_each_rejection_at_its_first_failing_stage():
    stages = ("fit", "refine", "evaluator")
    scenes = [
        {"attempts": {1: 4, 8: 2}, "passed": {1: {"fit": 3, "refine": 2, "evaluator": 1}, 8: {"fit": 2, "refine": 2, "evaluator": 2}},
         "type_seconds": {1: {"fit": 2.0, "refine": 1.0, "evaluator": 1.0}, 8: {"fit": 1.0, "refine": 1.0, "evaluator": 2.0}}},
        {"attempts": {1: 4, 8: 2}, "passed": {1: {"fit": 0, "refine": 0, "evaluator": 0}, 8: {"fit": 1, "refine": 0, "evaluator": 0}},
         "type_seconds": {1: {"fit": 2.0}, 8: {"fit": 0.5, "refine": 0.5}}},
    ]  # fmt: skip
    f = funnel(scenes, [1, 8], stages)
    t1 = f["per_type"][1]
    assert t1["attempts"] == 8 and t1["validated"] == 1
    assert [t1["stages"][s]["rejected"] for s in stages] == [5, 1, 1]
    for row in f["per_type"].values():  # rejected shares + validated share = 1
        assert sum(r["rejected_share"] for r in row["stages"].values()) + row["validated"] / row["attempts"] == pytest.approx(1.0, abs=1e-3)
    assert f["stage_seconds_share"] == {"fit": 0.5, "refine": 0.2273, "evaluator": 0.2727}  # of 11 s
    assert f["stage_rejection_share"]["fit"] == pytest.approx(6 / 12, abs=1e-4)
    assert t1["stages"]["fit"]["seconds_share"] == pytest.approx(4 / 11, abs=1e-4)
    md = funnel_markdown(f, stages, {1: "Large_Diameter"})
    assert md[2].startswith("| type | attempts | validated | fit | refine | evaluator |")
    assert "| 1 Large_Diameter | 8 | 1 | 36.4 / 62 | 9.1 / 12 | 9.1 / 12 |" in md
    assert md[-1].startswith("| all | 12 | 3 | 50.0 / 50 |")


def test_bench_subset_spreads_over_kinds_even_when_a_stride_would_alias():
    from ragrasp.bench.synthesis import spread_subset

    kinds = ("box", "cylinder", "rounded_box")
    ids = [f"{kinds[i % 3]}_{i:03d}/scale{s}" for i in range(18) for s in ("060", "100")]
    pick = spread_subset(ids, 6)
    assert {p.split("_0")[0] for p in pick} == set(kinds)  # every 6th scene would be boxes only
    assert {p.split("/")[1] for p in pick} == {"scale060", "scale100"}
    assert len(set(pick)) == 6 and sorted(spread_subset(ids, 100)) == sorted(ids)  # all of them, each once


# ---------------------------------------------------------------------------------------------
# the Dec 23 speed-ups: same arithmetic as the calls they replace


def test_cross3_and_norm_are_numpys_bit_for_bit():
    from ragrasp.synthesis.vec import cross3, norm

    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(40, 1, 3)), rng.normal(size=(40, 6, 3))  # broadcasting, as in qp.contact_basis
    assert np.array_equal(cross3(a, b), np.cross(a, b))
    x = rng.normal(size=(50, 7, 3)) * np.logspace(-9, 3, 50)[:, None, None]
    for axis, keep in ((-1, False), (1, True), (0, False)):
        assert np.array_equal(norm(x, axis=axis, keepdims=keep), np.linalg.norm(x, axis=axis, keepdims=keep))
    assert np.array_equal(norm(x[:, 0, :2], axis=1), np.linalg.norm(x[:, 0, :2], axis=1))  # a strided view


def test_batched_closure_errors_equal_one_qp_at_a_time():
    """The fit's init filter solves its QPs in a batch; each error must be exactly the one
    `solve_contact_qp` gives (a changed bit could flip an init across qp_tol)."""
    from ragrasp.synthesis.qp import closure_errors, solve_contact_qp

    rng = np.random.default_rng(5)
    pts = rng.normal(scale=0.03, size=(24, 5, 3))
    nrm = -pts + rng.normal(scale=0.01, size=pts.shape)  # roughly into a ball: some close, some do not
    errs = closure_errors(pts, nrm, 0.2, 0.001)
    one = np.array([solve_contact_qp(p, n, np.zeros(3), 0.2, 0.001).error for p, n in zip(pts, nrm)])
    assert np.array_equal(errs, one)
    assert (errs < 0.05).any() and (errs >= 0.05).any()  # both sides of the fit's qp_tol occur


def test_spring_wrenches_at_the_centre_of_mass_equal_forces_at_the_pads():
    """The refine applies every spring as one `xfrc_applied` row (force, torque about the body's
    centre of mass) instead of mj_applyFT at the pad point: the generalised forces must agree."""
    import mujoco

    from ragrasp.synthesis.refine import SynthesisScene, wrist_pose
    from ragrasp.synthesis.templates import templates_for
    from ragrasp.synthesis.vec import cross3

    scene = SynthesisScene(box_asset((0.03, 0.03, 0.03), "cube60"))
    m, d = scene.model, scene.data
    tmpl = templates_for(1)[0]
    scene.set_state(wrist_pose(np.eye(3), np.array([0.0, -0.09, 0.0]), tmpl.joints))
    bodies = np.array([scene.body_id[c.body] for c in tmpl.contacts])
    pts = d.xpos[bodies] + np.einsum("kij,kj->ki", d.xmat[bodies].reshape(-1, 3, 3), [c.point for c in tmpl.contacts])
    f = np.random.default_rng(0).normal(size=pts.shape)
    for k, b in enumerate(bodies):
        mujoco.mj_applyFT(m, d, f[k], np.zeros(3), pts[k], int(b), d.qfrc_applied)
    mujoco.mj_forward(m, d)
    at_pads = d.qfrc_smooth.copy()
    d.qfrc_applied[:] = 0.0
    np.add.at(d.xfrc_applied, bodies, np.concatenate([f, cross3(pts - d.xipos[bodies], f)], axis=1))
    mujoco.mj_forward(m, d)
    assert np.allclose(d.qfrc_smooth, at_pads, rtol=1e-9, atol=1e-9)


def test_palm_press_moves_the_wrist_along_the_palm_normal_by_gap_plus_push():
    from ragrasp.synthesis.squeeze import palm_press

    assert np.array_equal(palm_press([], [], 0.002), np.zeros(3))
    off = palm_press([[0.0, 2.0, 0.0], [0.0, 1.0, 0.0]], [0.001, 0.003], 0.002)
    assert np.allclose(off, [0.0, 0.004, 0.0])
    assert np.allclose(palm_press([[1.0, 0.0, 0.0]], [-0.001], 0.002), [0.002, 0.0, 0.0])  # overlap: push only
