# demo: the demo-scale run whose report is committed under docs/results/demo/ -- every stage (objects,
# views, Stage 0, completion, Base and +Comp nflow, diffusion, Stage I, Stage III + the four ablation rows,
# Fig. 5, Stage II + Table 2 / Fig. 6) on 54 procedural objects x 2 scales = 108
# scenes (18 held-out objects) and every templated grasp type (issue #23, item 3). Stage 0 runs 16
# initialisations per (scene, type): at 8 only 7 of the 14 types reached 100 validated grasps on these
# scenes, at 16 13 of 14 (Small Diameter, type 2, gets single digits: the set has no object thin enough).
# Earlier runs with the six high-yield types only: 68 min from empty (Dec 18), 83 min (Dec 23, with diffusion).
# Since issue #32 a procedural source yields its sphere once (every normalised sphere is one shape): the 54
# slots give 49 objects (sphere_002 kept, sphere_011 ... _047 were its twins); the committed report is of
# the 54-object set (commit 63a721a).
name: demo
objects:
  source: procedural
  n_objects: 54
  seed: 0
  scales: [0.06, 0.10]
perception:
  n_views: 4
  n_points: 4096
  backend: auto
builtin_grasps:
  per_scene: 1
  seed: 0
evaluation:
  workers: 2
  grasps_per_task: 64
synthesis:
  types: [1, 2, 3, 6, 7, 8, 9, 11, 13, 14, 16, 24, 26, 27]
  n_inits: 16
  seed: 0
learning:
  preset: demo
  device: cpu  # auto | cpu | cuda (auto: CUDA when torch sees one); cpu is the tested default
  methods: [nflow, diffusion]
  train_overrides: {batch_size: 64, n_points: 512, max_iter: 1500, val_every: 250, val_batches: 2, ckpt_every: 375}
  n_candidates: 100
  keep: 10
  # the +Comp nflow on one torch thread (the default): on 2 it took 0.364 s vs 0.449 s per iteration
  # alone on a quiet box, but in the all-types demo run (Dec 23, d430c81) it shared the cores with the
  # other models' held-out evaluations for most of its run and took 1.4 s per iteration (two threads
  # waiting on each other on one free core), 0.49 s only once alone: 28 min for 1500 iterations
completion:
  steps: 1200
  batch_size: 16
  n_partial: 512
stage1:
  # 8 per (training scene, type): with 14 types that is 8,064 attempts per round (6,912 with six types at 16)
  n_pred: 8
  candidates_factor: 10
stage3:
  # 3 retrieved latents + jittered fill (sigma 0.25, the Stage3Config default): the highest GSR of seven
  # settings on the validation run demo_val, whose held-out objects are demo training objects none of its
  # models saw (python -m ragrasp.studies.gai_tune --profile demo_val.yaml --unseen;
  # docs/results/history.md). fill / jitter: the Stage3Config defaults.
  n_retr: 3
  bootstrap: 1000
  # Fig. 5 on the two types it used with six types (its default, the first two types, would now be
  # Small Diameter, which Stage 0 cannot fill)
  fig5_types: [1, 6]
stage2:
  selector: {max_iter: 1000, val_fraction: 0.0}
# Stage I+ (the data flywheel, issue #23 item 4: Base / +Comp nflows retrained from scratch on Stage 0 ∪
# D^succ, Stage I once more, Table 4's Base₁ / GAI₁ rows) is off here: it was measured once, switched on,
# in the run at d430c81 (held-out and test-set rows in the README). With it the chain's work is about 278
# CPU-minutes, 139 min of both cores (the demo's target is 120 min on 2 cores); it adds about 78. To run
# it, copy this file, set `flywheel: {enabled: true}` and a new `name` (its own run folder).
flywheel:
  enabled: false
# The test set, read only by `python -m ragrasp.testset.read --profile demo` (every read is a line of
# docs/results/demo/test_ledger.jsonl): the objects of a fresh procedural seed under 'test_s1_' ids, plus
# real household meshes shipped in the pybullet wheel (bunny, duck, mug, teddy). Needs pybullet (dev extra).
# Left out (issue #32): the shape twins of training objects, measured by ragrasp/objects/twins.py (surface
# distance on a unit diagonal, twin at <= 0.01): the seed-1 sphere (every normalised sphere is one shape),
# the soccer ball (0.0008 from the training sphere), a cylinder (0.0008), two capsules (0.009, 0.003)
# and two ellipsoids (0.006, 0.006) of aspect ratios a training shape has. 11 procedural + 4 real objects.
# (Reads 1-3 had all 18 + 5, twins included: docs/results/demo/test_ledger_history_twins.jsonl.)
test_objects:
  scales: [0.06, 0.10]
  exclude: [test_s1_cylinder_001, test_s1_sphere_002, test_s1_capsule_003, test_s1_ellipsoid_004, test_s1_capsule_012,
            test_s1_ellipsoid_013, test_real_soccerball]
  sources:
    - {source: procedural, n_objects: 18, seed: 1, id_prefix: test_s1_}
    - source: pybullet_data_meshes
      id_prefix: test_real_
      files: [bunny.obj, duck_vhacd.obj, objects/mug_col.obj, teddy2_VHACD_CHs.obj, soccerball.obj]
