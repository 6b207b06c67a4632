# tiny_import: the imported-dataset path on CI scale. The training dataset is not synthesized: the
# DexGraspBench files under dataset.path are imported, every grasp judged once by our evaluator, and
# that store feeds every later stage. The files are made offline from the tiny run (no third-party
# data): run the tiny pipeline, then
#   python -m ragrasp.testing.make_fixture --profile tiny --out storage/fixtures/tiny_import
# Object matching: a grasp's obj_path basename ('meshes/peer_box_000' -> 'peer_box_000') is the mesh
# file <mesh_dir>/peer_box_000.obj; its obj_scale must be one of objects.scales.
name: tiny_import
objects:
  source: mesh_folder
  mesh_dir: storage/fixtures/tiny_import/meshes
  scales: [0.06, 0.08]
dataset:
  source: import
  format: dgb
  path: storage/fixtures/tiny_import/dgb
perception:
  n_views: 4
  n_points: 4096
  backend: auto
builtin_grasps:
  per_scene: 4
  seed: 0
evaluation:
  workers: 2
  grasps_per_task: 8
learning:
  preset: tiny
  methods: [nflow, diffusion]
  n_candidates: 100
  keep: 10
completion:
  steps: 60
  batch_size: 8
  n_partial: 256
stage1:
  n_pred: 4
  candidates_factor: 5
stage3:
  bootstrap: 200
stage2:
  selector: {max_iter: 200, val_fraction: 0.0, ckpt_every: 100, val_every: 50}
# The test set: the same fresh procedural seed as tiny's (python -m ragrasp.testset.read --profile tiny_import;
# nothing else reads it). Its shapes share neither id nor origin with the imported objects (tiny's seed 0).
test_objects:
  source: procedural
  n_objects: 4
  seed: 1
  kinds: [box, cylinder, capsule, sphere]
  id_prefix: test_s1_
  # a normalised sphere is every sphere (no shape parameter left): seed 1's is the run's, so it is left out
  exclude: [test_s1_sphere_003]
  scales: [0.06]
