"""Stage-0 synthesizer: SDFs, fit, QP, squeeze, and the end-to-end typed synthesis."""

import numpy as np
import pytest
import trimesh

from ragrasp.dataset.schema import TYPE_NAMES
from ragrasp.hand.limits import joint_limits
from ragrasp.objects.asset import ConvexPart, ObjectAsset, Primitive
from ragrasp.sim.evaluator import evaluate_grasp_set, lookup_from
from ragrasp.sim.scene import GraspScene
from ragrasp.synthesis.config import FitConfig
from ragrasp.synthesis.fit import fit_loss, fit_type, gauss_newton, initial_poses
from ragrasp.synthesis.labels import query_contacts, satisfies_groups
from ragrasp.synthesis.qp import solve_contact_qp
from ragrasp.synthesis.sdf import ConvexMeshSDF, ObjectSDF, PrimitiveSDF, sample_surface
from ragrasp.synthesis.squeeze import ROW_SUM, contact_joint_torques, squeeze_delta
from ragrasp.synthesis.synthesizer import STAGES, synthesize_scene
from ragrasp.synthesis.templates import AUTHORED_TYPES, BODY_GROUPS, TYPE_CLASS, hand_frame_contacts, templates_for
from tests.shapes import box_asset, cylinder_asset

POWER = (1, 11, 26)
CUBE = box_asset((0.035, 0.035, 0.035), object_id="cube70")
CYLINDER = cylinder_asset()

# ---------------------------------------------------------------------------------------------
# signed distances


def _rot_quat():
    q = np.array([0.9, 0.2, -0.3, 0.25])
    return tuple(q / np.linalg.norm(q))


def _ellipsoid_mesh(radii):
    m = trimesh.creation.icosphere(6, 1.0)
    m.vertices *= radii
    return m


_SHAPES = {
    "box": (Primitive("box", (0.03, 0.02, 0.045), (0.01, -0.005, 0.002), _rot_quat()),
            lambda: trimesh.creation.box((0.06, 0.04, 0.09))),
    "sphere": (Primitive("sphere", (0.035,)), lambda: trimesh.creation.icosphere(6, 0.035)),
    "cylinder": (Primitive("cylinder", (0.025, 0.04), (0.0, 0.01, 0.0), _rot_quat()),
                 lambda: trimesh.creation.cylinder(0.025, 0.08, sections=512)),
    "capsule": (Primitive("capsule", (0.02, 0.03)), lambda: trimesh.creation.capsule(0.06, 0.02, count=[128, 128])),
    "ellipsoid": (Primitive("ellipsoid", (0.05, 0.03, 0.02)), lambda: _ellipsoid_mesh((0.05, 0.03, 0.02))),
}  # fmt: skip


def _posed(mesh, prim):
    t = np.eye(4)
    t[:3, :3] = trimesh.transformations.quaternion_matrix(prim.quat)[:3, :3]
    t[:3, 3] = prim.pos
    return mesh.copy().apply_transform(t)


@pytest.mark.parametrize("kind", list(_SHAPES))
def test_primitive_sdf_matches_trimesh(kind):
    prim, make_mesh = _SHAPES[kind]
    mesh = _posed(make_mesh(), prim)
    x = np.random.default_rng(1).uniform(-0.07, 0.07, (400, 3))
    q = PrimitiveSDF(prim).query(x)
    expect = -trimesh.proximity.signed_distance(mesh, x)  # trimesh: positive inside
    assert np.max(np.abs(q.dist - expect)) < 3e-4, kind  # tessellation error only
    assert np.allclose(np.linalg.norm(q.normal, axis=1), 1.0)
    assert np.max(np.abs(PrimitiveSDF(prim).query(q.closest).dist)) < 1e-5  # closest points on the surface
    # the closest point is dist away along the normal
    assert np.allclose(q.closest + q.dist[:, None] * q.normal, x, atol=1e-5)


def test_convex_hull_sdf_exact_and_planes():
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(30, 3))
    pts = 0.04 * pts / np.linalg.norm(pts, axis=1, keepdims=True)
    mesh = trimesh.convex.convex_hull(pts)
    sdf = ConvexMeshSDF(mesh.vertices, mesh.faces)
    x = rng.uniform(-0.07, 0.07, (400, 3))
    expect = -trimesh.proximity.signed_distance(mesh, x)
    exact = sdf.query(x, exact=True)
    assert np.max(np.abs(exact.dist - expect)) < 1e-7
    planes = sdf.query(x)  # max over face planes: exact inside, a lower bound outside
    inside = expect < 0
    assert np.allclose(planes.dist[inside], expect[inside], atol=1e-7)
    assert np.all(planes.dist <= expect + 1e-7)


def test_fine_hull_plane_reduction_stays_accurate():
    mesh = trimesh.creation.icosphere(5, 0.04)  # 20480 faces -> binned planes
    sdf = ConvexMeshSDF(mesh.vertices, mesh.faces, max_planes=512)
    assert len(sdf.offsets) <= 512
    x = np.random.default_rng(3).normal(size=(300, 3))
    x = x / np.linalg.norm(x, axis=1, keepdims=True) * np.random.default_rng(4).uniform(0.02, 0.06, (300, 1))
    expect = np.linalg.norm(x, axis=1) - 0.04
    assert np.max(np.abs(sdf.query(x).dist - expect)) < 1.5e-3


def test_compound_sdf_is_min_over_parts():
    a, b = box_asset((0.03, 0.01, 0.01)), cylinder_asset(0.01, 0.03)
    parts = (a.parts[0], ConvexPart(b.parts[0].vertices + [0, 0, 0.03], b.parts[0].faces,
                                    Primitive("cylinder", (0.01, 0.03), (0.0, 0.0, 0.03))))  # fmt: skip
    asset = ObjectAsset("tee", "test", 0.07, parts)
    sdf = ObjectSDF.from_asset(asset)
    x = np.random.default_rng(5).uniform(-0.07, 0.07, (300, 3))
    each = [PrimitiveSDF(p.primitive).query(x).dist for p in parts]
    assert np.allclose(sdf.query(x).dist, np.minimum(*each))
    outside = np.minimum(*each) > 0
    _, dist, _ = trimesh.proximity.closest_point(asset.surface_mesh, x[outside])
    assert np.max(np.abs(sdf.query(x[outside]).dist - dist)) < 1e-3  # cylinder tessellation


def test_surface_samples_lie_on_the_union_surface():
    sdf = ObjectSDF.from_asset(CYLINDER)
    pts, nrm = sample_surface(CYLINDER, sdf, 200, np.random.default_rng(0))
    assert len(pts) > 150
    assert np.max(np.abs(sdf.query(pts).dist)) < 1e-6
    assert np.allclose(np.linalg.norm(nrm, axis=1), 1.0)


# ---------------------------------------------------------------------------------------------
# templates, fit, QP, squeeze


def test_templates_cover_power_precision_intermediate():
    assert len(AUTHORED_TYPES) >= 8
    assert {TYPE_CLASS[t] for t in AUTHORED_TYPES} == {"power", "precision", "intermediate"}
    for t in AUTHORED_TYPES:
        assert t in TYPE_NAMES and 1 <= t <= 33
        for v in templates_for(t):
            assert v.joints.shape == (22,)
            pts, nrm = v.hand_contacts
            assert pts.shape == (len(v.contacts), 3) and np.allclose(np.linalg.norm(nrm, axis=1), 1.0)
            groups = {b for g in v.required_groups for b in g}
            assert groups == set(v.contact_bodies)  # every annotated body sits in a required group
            for g in v.required_groups:
                assert any(set(g) <= set(members) for members in BODY_GROUPS.values())
    with pytest.raises(KeyError, match="authored"):
        templates_for(19)


def test_pad_points_lie_on_the_collision_capsules():
    """Every pad point of every template lies on its body's collision geom surface."""
    import mujoco

    from ragrasp.hand.kinematics import _hand_model
    from ragrasp.synthesis.templates import _fk

    m = _hand_model()
    for tmpl in [templates_for(t)[0] for t in AUTHORED_TYPES]:
        _check_pads(m, tmpl, _fk(tmpl.joints), mujoco)


def _check_pads(m, tmpl, d, mujoco):
    pts, _ = hand_frame_contacts(tmpl.joints, tmpl.contacts)
    for c, p in zip(tmpl.contacts, pts):
        g = m.geom("robot0:C_" + ("palm0" if c.body == "palm" else c.body)).id
        rot = d.geom_xmat[g].reshape(3, 3)
        local = rot.T @ (p - d.geom_xpos[g])
        size = m.geom_size[g]
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            axis = np.array([0.0, 0.0, np.clip(local[2], -size[1], size[1])])
            dist = np.linalg.norm(local - axis) - size[0]
        else:
            dist = np.max(np.abs(local) - size[:3])
        assert abs(dist) < 2e-3, (c.body, dist)  # Dexonomy's 2 mm annotation tolerance


def _nominal_object(type_id: int, size: float):
    """The primitive a variant was authored on: a long cylinder of radius `size` for the wraps, a
    slab of half-thickness `size` (index side vs thumb pad) for Lateral."""
    if type_id == 16:
        return box_asset((0.02, size, 0.02), object_id=f"slab{size * 1000:.0f}")
    return cylinder_asset(radius=size, half_length=0.06, object_id=f"bar{size * 1000:.0f}")


@pytest.mark.parametrize("type_id", [2, 3, 16])
def test_every_variant_fits_its_own_nominal_object(type_id):
    """Each variant of the small-object types passes the rigid fit's filters on a primitive of its
    own nominal size: every contact within 3.2 cm, mean normal error within MAX_DN2 (worst within
    max_dn2), hand skeleton no deeper than skeleton_tol. Fails for pasted joint values that do not
    form the grasp, or a size that does not match its joints (a tight wrap on a fat bar penetrates)."""
    cfg = FitConfig()
    for tmpl in templates_for(type_id):
        asset = _nominal_object(type_id, tmpl.size)
        sdf = ObjectSDF.from_asset(asset)
        rng = np.random.default_rng(0)
        pts, nrm = sample_surface(asset, sdf, 32, rng)
        res = fit_type(sdf, (tmpl,), pts, nrm, rng, cfg, want=10**6)
        ok = res.loss_ok(cfg) & (res.penetration <= cfg.skeleton_tol)
        assert ok.any(), (tmpl.key, float(np.min(res.max_d2)), float(np.min(res.mean_dn2)),
                          float(np.nanmin(res.penetration)) if np.isfinite(res.penetration).any() else None)


def test_lateral_variants_are_antipodal_pinches():
    """A two-contact pinch closes only if its pad normals oppose each other along the line between
    the pads (the init QP's friction cone at mu 0.2 is 11 deg): Lateral variants whose thumb pad and
    index side were ~50 deg off antiparallel failed most fitted inits on the QP filter."""
    for tmpl in templates_for(16):
        (p_ff, p_th), (n_ff, n_th) = tmpl.hand_contacts
        line = (p_th - p_ff) / np.linalg.norm(p_th - p_ff)
        assert np.degrees(np.arccos(np.clip(-n_ff @ n_th, -1, 1))) < 12.0, tmpl.key
        assert np.degrees(np.arccos(np.clip(n_ff @ line, -1, 1))) < 20.0, tmpl.key
        assert np.degrees(np.arccos(np.clip(-n_th @ line, -1, 1))) < 20.0, tmpl.key
        assert abs(np.linalg.norm(p_th - p_ff) - 2 * tmpl.size) < 0.003, tmpl.key  # the size is the pinched half-width


def test_fit_reduces_the_loss():
    sdf = ObjectSDF.from_asset(CYLINDER)
    tmpl = templates_for(8)[1]
    rng = np.random.default_rng(0)
    pts, nrm = sample_surface(CYLINDER, sdf, 32, rng)
    h, m = tmpl.hand_contacts
    rot, t = initial_poses(pts, nrm, h[[0] * len(pts)], m[[0] * len(pts)], np.arange(4) * np.pi / 2)
    before = fit_loss(sdf, tmpl, rot, t)
    rot2, t2 = gauss_newton(sdf, rot, t, h, m, FitConfig(), 20)
    after = fit_loss(sdf, tmpl, rot2, t2)
    assert np.mean(after) < 0.6 * np.mean(before)
    rot3, t3 = gauss_newton(sdf, rot, t, h, m, FitConfig(), 20, keep_best=True)
    best = fit_loss(sdf, tmpl, rot3, t3)
    assert np.all(best <= before + 1e-12) and np.all(best <= after + 1e-12)
    assert np.allclose(np.linalg.det(rot2), 1.0) and np.allclose(rot2 @ np.transpose(rot2, (0, 2, 1)), np.eye(3))
    res = fit_type(sdf, templates_for(1), pts, nrm, rng)
    assert res.passed(FitConfig()).any()
    assert np.all(np.diff(res.loss) >= 0)  # best first


def test_qp_antipodal_pinch_closes_single_contact_does_not():
    pinch = solve_contact_qp([[0.02, 0, 0], [-0.02, 0, 0]], [[-1, 0, 0], [1, 0, 0]])
    assert pinch.error < 1e-6
    assert np.isclose(pinch.normal_force.sum(), 1.0) and np.allclose(pinch.normal_force, 0.5, atol=1e-3)
    single = solve_contact_qp([[0.02, 0, 0]], [[-1, 0, 0]])
    assert single.error > 0.9
    same_side = solve_contact_qp([[0.02, 0, 0], [0.02, 0.01, 0]], [[-1, 0, 0], [-1, 0, 0]])
    assert same_side.error > 0.9
    # friction lets a slightly tilted pinch close, not a 45-degree one at mu = 0.2
    tilt = np.radians(8.0)
    ok = solve_contact_qp([[0.02, 0, 0], [-0.02, 0, 0]], [[-np.cos(tilt), np.sin(tilt), 0], [1, 0, 0]], mu=0.2)
    bad = solve_contact_qp([[0.02, 0, 0], [-0.02, 0, 0]], [[-0.7071, 0.7071, 0], [1, 0, 0]], mu=0.2)
    assert ok.error < 5e-3 < 0.05 < bad.error  # (the spreading regulariser costs ~1e-3)
    # an external wrench is balanced when the cones allow it
    held = solve_contact_qp([[0.02, 0, 0], [-0.02, 0, 0]], [[-1, 0, 0], [1, 0, 0]], w_ext=[0, 0, 0.2, 0, 0, 0])
    assert held.error < 1e-4 and np.isclose(held.forces.sum(axis=0)[2], -0.2, atol=1e-3)


def test_squeeze_delta_pushes_into_the_object():
    import mujoco

    scene = GraspScene.build(CUBE)
    tmpl = templates_for(8)[2]
    pose = np.concatenate([[0.0, 0.1, 0.0, 1.0, 0.0, 0.0, 0.0], tmpl.joints])  # object far: no contacts
    pts, nrm = hand_frame_contacts(tmpl.joints, tmpl.contacts)
    world = pts + pose[:3]
    bodies = [c.body for c in tmpl.contacts]
    forces = 2.0 * nrm  # the hand pushes along its pad normals, into an object there
    tau = contact_joint_torques(scene, pose, bodies, world, forces)
    dq = squeeze_delta(tau, kp=5.0)
    assert np.allclose(dq * 5.0 * ROW_SUM, tau)
    assert set(np.unique(ROW_SUM)) == {1.0, 2.0}
    m, d = scene.model, scene.data
    scene.set_pose(pose)
    jacp = np.zeros((3, m.nv))
    from ragrasp.hand.constants import JOINT_NAMES

    dadr = [m.jnt_dofadr[m.joint("robot0:" + n).id] for n in JOINT_NAMES]
    for b, p, f in zip(bodies, world, forces):
        mujoco.mj_jac(m, d, jacp, None, p, m.body("robot0:" + b).id)
        assert (jacp[:, dadr] @ dq) @ f > 0  # each contact point moves along its push direction


# ---------------------------------------------------------------------------------------------
# end to end


@pytest.fixture(scope="module")
def synthesized():
    return {
        "cube": synthesize_scene(CUBE, types=POWER + (8, 24), n_inits=6, seed=0),
        "cylinder": synthesize_scene(CYLINDER, types=POWER + (8,), n_inits=4, seed=0),
    }


@pytest.mark.parametrize("name", ["cube", "cylinder"])
def test_synthesizer_yields_validated_typed_grasps(synthesized, name):
    res = synthesized[name]
    asset = CUBE if name == "cube" else CYLINDER
    assert len(res) >= 1
    # the cube's power attempts left little-finger joints 0.013-0.018 rad past their limits; clipped
    # onto them (the stored pose must be legal) LF meets MF, so there only precision types validate
    assert set(res.type_ids.tolist()) & set(POWER if name == "cylinder" else (8, 24)), res.passed
    lo, hi = joint_limits()
    for poses in (res.grasps.pregrasp, res.grasps.grasp):
        assert np.all(poses[:, 7:] >= lo) and np.all(poses[:, 7:] <= hi)  # stored poses re-import exactly
    # every returned grasp passes the evaluator again ...
    table = evaluate_grasp_set(res.grasps, lookup_from([asset]), workers=1)
    assert all(table.column("success").to_pylist())
    assert res.metrics.column("type_id").to_pylist() == res.type_ids.tolist()
    # ... and its actual contacts satisfy its type's required groups
    scene = GraspScene.build(asset)
    for tid, grasp in zip(res.type_ids, res.grasps.grasp):
        groups = templates_for(int(tid))[0].required_groups
        ok, missing = satisfies_groups(scene, grasp, groups)
        assert ok, (tid, missing)
        assert query_contacts(scene, grasp).min_hand_object > -0.0015
    # squeeze differs from the grasp only in the joints; the pregrasp clears the object
    assert np.allclose(res.grasps.squeeze[:, :7], res.grasps.grasp[:, :7])
    assert np.all(np.abs(res.grasps.squeeze[:, 7:] - res.grasps.grasp[:, 7:]).max(axis=1) > 1e-3)
    for pre in res.grasps.pregrasp:
        assert query_contacts(scene, pre, 0.015).hand_object == []


def test_rejections_carry_stage_and_reason(synthesized):
    for res in synthesized.values():
        rows = res.rejections.to_pylist()
        assert rows, "some attempts are expected to fail"
        for r in rows:
            assert r["stage"] in STAGES and r["reason"]
            assert r["type_id"] in res.attempts
        # every attempt ends validated or rejected exactly once
        for tid, n in res.attempts.items():
            n_rej = sum(1 for r in rows if r["type_id"] == tid)
            assert n_rej + int(np.sum(res.type_ids == tid)) == n
            assert res.passed[tid]["evaluator"] == int(np.sum(res.type_ids == tid))
            counts = [res.passed[tid][s] for s in STAGES]
            assert counts == sorted(counts, reverse=True)


def test_synthesis_is_deterministic_per_seed(synthesized):
    again = synthesize_scene(CYLINDER, types=POWER + (8,), n_inits=4, seed=0)
    first = synthesized["cylinder"]
    assert np.array_equal(again.type_ids, first.type_ids)
    for key in ("pregrasp", "grasp", "squeeze"):
        assert np.array_equal(getattr(again.grasps, key), getattr(first.grasps, key))
    assert again.rejections.equals(first.rejections)
    other = synthesize_scene(CYLINDER, types=(1,), n_inits=4, seed=1)
    same_types = synthesize_scene(CYLINDER, types=(1,), n_inits=4, seed=0)
    # compare every attempt that reached the evaluator (not only the validated ones, which could be
    # none): the seed must change each attempt's initialisation, not just which attempts validate
    assert other.evaluated is not None and same_types.evaluated is not None
    assert len(other.evaluated) > 0 and len(same_types.evaluated) > 0, (other.passed, same_types.passed)
    gap = np.linalg.norm(other.evaluated.grasp[:, None, :] - same_types.evaluated.grasp[None], axis=-1)
    assert gap.min() > 1e-3


def test_manifest_success_rates_count_evaluator_failures_of_a_real_shard(tmp_path):
    """#8 item 8: a Stage 0 shard keeps only successes; its evaluator failures must still be counted."""
    from ragrasp.dataset.manifest import build_manifest, type_success_rates
    from ragrasp.dataset.store import write_shard
    from ragrasp.synthesis.shard import result_to_shard

    from ragrasp.sim.protocol import EvalProtocol

    # a harsher judge (6x the protocol's push) so that candidates that pass every synthesis stage
    # fail in the evaluator (measured: all 4 Large Diameter attempts slip under -z)
    res = synthesize_scene(CYLINDER, types=(1,), n_inits=4, seed=0, protocol=EvalProtocol(force_accel=60.0))
    eval_fail = {}
    for r in res.rejections.to_pylist():
        if r["stage"] == "evaluator":
            eval_fail[r["type_id"]] = eval_fail.get(r["type_id"], 0) + 1
    assert eval_fail, "the strict protocol is expected to fail some candidates"
    write_shard(tmp_path, result_to_shard(res, CYLINDER))
    rows = {r["type_id"]: r for r in build_manifest(tmp_path).objects.to_pylist()}
    rates = type_success_rates(build_manifest(tmp_path, write=False).objects, CYLINDER.object_id)
    for tid in res.attempts:
        n_ok = int(np.sum(res.type_ids == tid))
        n_eval = n_ok + eval_fail.get(tid, 0)
        assert rows[tid]["n_evaluated"] == n_eval == res.passed[tid][STAGES[-2]]
        assert rows[tid]["n_success"] == n_ok
        if n_eval:
            assert rates[tid] == pytest.approx(n_ok / n_eval)
        else:
            assert np.isnan(rates[tid])
    assert any(rates[t] < 1.0 for t in eval_fail)


# ---------------------------------------------------------------------------------------------
# type labels: required and forbidden zones under load


def _zones(*contacts):
    from ragrasp.synthesis.type_rules import LoadedContact, contact_zones

    return contact_zones([LoadedContact(b, f, tip) for b, f, tip in contacts])


def test_palm_free_fingertip_claw_is_not_a_power_grasp():
    from ragrasp.synthesis.type_rules import rule_for, satisfied_types

    claw = _zones(*((f + "distal", 1.0, True) for f in ("ff", "mf", "rf", "lf", "th")))
    for power in (1, 2, 3, 11, 26):
        assert not rule_for(power).holds(claw), power
    assert satisfied_types(claw) == (13,)  # Precision Sphere only: Quadpod forbids the little finger
    assert rule_for(27).violations(claw) == ["forbidden lf"]


def test_precision_labels_forbid_the_palm_and_unused_fingers():
    from ragrasp.synthesis.type_rules import rule_for, satisfied_types

    pinch = _zones(("ffdistal", 1.0, False), ("thdistal", 1.0, False))
    assert satisfied_types(pinch) == (9,)  # Palmar Pinch only: not Tripod, not Tip Pinch (pads)
    assert rule_for(9).violations(pinch | {"palm"}) == ["forbidden palm"]
    tripod = _zones(("ffdistal", 1.0, True), ("mfdistal", 1.0, True), ("thdistal", 1.0, True))
    assert satisfied_types(tripod) == (14,)  # no longer also Tip Pinch (mf forbidden there)
    assert "forbidden mf" in rule_for(24).violations(tripod)
    # tip vs pad is decided per finger by the larger load
    mixed = _zones(("ffdistal", 0.3, True), ("ffdistal", 1.0, False), ("thdistal", 1.0, False))
    assert "ff.pad" in mixed and "ff.tip" not in mixed


def test_type_rules_cover_every_authored_type():
    from ragrasp.synthesis.type_rules import TYPE_RULES

    assert set(TYPE_RULES) == set(AUTHORED_TYPES)


def test_validated_grasps_satisfy_their_rule_under_load(synthesized):
    """The label check reads the squeezed state: re-running it on every validated grasp agrees."""
    from ragrasp.synthesis.type_rules import rule_for, squeezed_zones

    for name, asset in (("cube", CUBE), ("cylinder", CYLINDER)):
        res = synthesized[name]
        scene = GraspScene.build(asset)
        assert len(res.also_satisfies) == len(res)
        for k, tid in enumerate(res.type_ids):
            g = res.grasps
            zones = squeezed_zones(scene, g.pregrasp[k], g.grasp[k], g.squeeze[k])
            assert rule_for(int(tid)).holds(zones), (name, tid, zones)
            assert int(tid) in res.also_satisfies[k]
        labelled = [r for r in res.rejections.to_pylist() if r["stage"] == "label"]
        assert all(r["reason"].startswith("squeezed contacts: ") for r in labelled)


# ---------------------------------------------------------------------------------------------
# the ledger and the stage list


def test_ledger_owns_counts_rejections_and_timings():
    from ragrasp.synthesis.ledger import REJECTION_COLUMNS, Ledger, Rejection

    led = Ledger("obj@1.00", ("fit", "refine", "evaluator"))
    led.open_type(8, 3)
    led.passes(8, "fit", 3)
    assert led.record(8, 0, "refine", object()) is True
    assert led.record(8, 1, "refine", Rejection("joint limits exceeded")) is False
    led.reject(8, 2, "fit", "too few inits")
    with led.timed("refine"):
        sum(range(1000))
    assert led.attempts == {8: 3} and led.passed[8] == {"fit": 3, "refine": 1, "evaluator": 0}
    assert led.seconds["refine"] > 0 and led.seconds["fit"] == 0
    table = led.rejection_table()
    assert table.column_names == list(REJECTION_COLUMNS)
    assert table.to_pylist() == [
        {"scene_id": "obj@1.00", "type_id": 8, "attempt": 1, "stage": "refine", "reason": "joint limits exceeded"},
        {"scene_id": "obj@1.00", "type_id": 8, "attempt": 2, "stage": "fit", "reason": "too few inits"},
    ]
    with pytest.raises(KeyError, match="unknown stage 'label'.*fit"):
        led.reject(8, 0, "label", "x")
    with pytest.raises(KeyError, match="type 3 was not opened"):
        led.passes(3, "fit")


def test_stage_list_matches_the_ledger_stages_and_rejects_with_reasons():
    from ragrasp.sim.protocol import EvalProtocol
    from ragrasp.synthesis.config import SynthesisConfig
    from ragrasp.synthesis.ledger import Rejection
    from ragrasp.synthesis.stages import CANDIDATE_STAGES, Candidate, SynthesisContext, contact_groups_stage

    assert STAGES == ("fit", *(n for n, _ in CANDIDATE_STAGES), "evaluator")
    ctx = SynthesisContext.build(CUBE, SynthesisConfig(), EvalProtocol(), seed=0)
    tmpl = templates_for(1)[0]
    bare = Candidate(1, 0, tmpl, np.eye(3), np.zeros(3), grasp=np.zeros(29), touching=())
    out = contact_groups_stage(bare, ctx)
    assert isinstance(out, Rejection) and out.reason.startswith("no contact on ")
