# demo_mixed: demo's pipeline on a mixed object set -- 27 procedural shapes and 27 pybullet random_urdfs
# blobs (unions of ready-made convex parts), 54 slots x 2 scales like demo (52 objects: a procedural source
# yields its sphere once, issue #32). Ids stay
# unique across the two sources ('box_000' ... and 'random_urdf_000' ...; a collision is a ConfigError
# naming both sources). Needs pybullet (dev extra). Its test set: a fresh procedural seed under 'test_'
# ids plus demo's five household meshes (a test source that re-reads a training mesh under another id is
# refused at load: ids *and* source objects must be disjoint).
name: demo_mixed
objects:
  scales: [0.06, 0.10]
  sources:
    - {source: procedural, n_objects: 27, seed: 0}
    - {source: pybullet_random_urdfs, limit: 27}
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
  types: [1, 6, 7, 8, 11, 26]
  n_inits: 8
  seed: 0
learning:
  preset: demo
  methods: [nflow, diffusion]
  train_overrides: {batch_size: 64, n_points: 512, max_iter: 1500, val_every: 250, val_batches: 2, ckpt_every: 250}
  n_candidates: 100
  keep: 10
completion:
  steps: 1200
  batch_size: 16
  n_partial: 512
stage1:
  n_pred: 16
  candidates_factor: 10
stage3:
  n_retr: 3
  bootstrap: 1000
stage2:
  selector: {max_iter: 1000, val_fraction: 0.0}
# Left out: the measured shape twins of training objects (ragrasp/objects/twins.py; see demo.yaml).
test_objects:
  scales: [0.06, 0.10]
  exclude: [test_s1_cylinder_001, test_s1_sphere_002, test_s1_capsule_003, test_s1_ellipsoid_004, test_real_soccerball]
  sources:
    - {source: procedural, n_objects: 12, seed: 1, id_prefix: test_s1_}
    - source: pybullet_data_meshes
      id_prefix: test_real_
      files: [bunny.obj, duck_vhacd.obj, objects/mug_col.obj, teddy2_VHACD_CHs.obj, soccerball.obj]
