# gai: the GAI benchmark profile (`python -m ragrasp.bench.gai`): the whole chain -- objects, views,
# Stage 0 on six high-yield types, completion, Base and +Comp nflow, Stage I, Stage III and the four
# ablation rows, Fig. 5 -- sized for <= 40 min on 2 cores from empty storage.
name: gai
objects:
  source: procedural
  n_objects: 24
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
  types: [1, 6, 7, 8, 11, 26]
  n_inits: 4
  seed: 0
learning:
  preset: demo
  methods: [nflow]
  train_overrides: {batch_size: 64, n_points: 512, max_iter: 800, val_every: 160, val_batches: 2, ckpt_every: 160}
  n_candidates: 100
  keep: 10
completion:
  steps: 800
  batch_size: 16
  n_partial: 512
stage1:
  n_pred: 10
  candidates_factor: 10
stage3:
  # n_retr / fill / jitter: the Stage3Config defaults (10 retrieved, jittered fill; chosen by ragrasp.studies.gai_tune)
  bootstrap: 1000
stage2:
  selector: {max_iter: 1000, val_fraction: 0.0}
