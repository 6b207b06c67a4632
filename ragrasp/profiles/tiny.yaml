# tiny: the CI / smoke profile. Eight scenes, four built-in grasps each; minutes on 2 cores.
name: tiny
objects:
  source: procedural
  n_objects: 4
  seed: 0
  kinds: [box, cylinder, capsule, sphere]
  scales: [0.06, 0.08]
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
synthesis:
  n_inits: 4
  seed: 0
learning:
  preset: tiny
  device: cpu  # auto | cpu | cuda (auto: CUDA when torch sees one); cpu is the tested default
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
  # n_retr / fill / jitter: the Stage3Config defaults (10 retrieved, jittered fill; chosen by ragrasp.studies.gai_tune)
  bootstrap: 200
stage2:
  selector: {max_iter: 200, val_fraction: 0.0, ckpt_every: 100, val_every: 50}
# The test set (python -m ragrasp.testset.read --profile tiny, nothing else reads it): a fresh procedural
# seed under its own ids ('test_s1_box_000', ...; the seed is in the prefix because the point-cloud
# store is keyed by scene id, so two test seeds must never share an id), none of which the run trains on, retrieves, validates or
# chooses on (profile validation refuses a shared id).
test_objects:
  source: procedural
  n_objects: 4
  seed: 1
  kinds: [box, cylinder, capsule, sphere]
  id_prefix: test_s1_
  # a normalised sphere is every sphere (no shape parameter left): seed 1's is the run's, so it is left out
  exclude: [test_s1_sphere_003]
  scales: [0.06]  # one scale: 4 scenes keep the CI read of the test set to minutes
# Stage I+ (the data flywheel): Base / +Comp nflows retrained on Stage 0 ∪ D^succ, Stage I once more, Table 4's
# Base₁ / GAI₁ rows. On in CI's profile because it is cheap here: +21 s wall for the whole tiny pipeline from
# empty storage (194 s -> 215 s, back to back on 2 loaded cores, Dec 23).
flywheel:
  enabled: true
