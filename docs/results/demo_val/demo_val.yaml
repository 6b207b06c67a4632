# demo_val: validation run of profile 'demo' (ragrasp.gai.validation_run): its training
# objects only (18 held-out objects excluded); Stage III settings are
# compared on this run's own held-out objects, which none of its models has seen.
name: demo_val
storage_root: storage
objects:
  source: procedural
  n_objects: 54
  seed: 0
  kinds:
  - box
  - cylinder
  - sphere
  - capsule
  - ellipsoid
  - rounded_box
  - superquadric
  - convex_hull
  - mallet
  scales:
  - 0.06
  - 0.1
  mesh_dir: null
  limit: null
  mass: 0.1
  decomposition: auto
  coacd:
    threshold: 0.1
    max_convex_hull: 8
    preprocess_resolution: 30
    resolution: 1000
    mcts_iterations: 50
    mcts_nodes: 10
    seed: 0
  exclude:
  - box_036
  - box_045
  - capsule_012
  - capsule_039
  - convex_hull_025
  - convex_hull_043
  - cylinder_001
  - cylinder_019
  - ellipsoid_040
  - ellipsoid_049
  - mallet_044
  - mallet_053
  - rounded_box_023
  - rounded_box_041
  - sphere_002
  - sphere_038
  - superquadric_006
  - superquadric_015
perception:
  n_views: 4
  n_points: 4096
  backend: auto
  seed: 0
builtin_grasps:
  per_scene: 1
  seed: 0
evaluation:
  workers: 2
  grasps_per_task: 64
  protocol:
    timestep: 0.004
    integrator: implicitfast
    cone: elliptic
    impratio: 10.0
    noslip_iterations: 2
    object_friction:
    - 0.6
    - 0.02
    - 0.0001
    object_condim: 4
    hand:
      kp: 5.0
      force_limit: 3.0
      damping: 0.05
      armature: 0.0002
      frictionloss: 0.01
      joint_margin: 0.0
      solref:
      - 0.005
      - 1.0
      solimp:
      - 0.5
      - 0.99
      - 0.0001
      - 0.5
      - 2.0
      friction:
      - 0.6
      - 0.02
      - 0.0001
      condim: 4
      geom_margin: 0.0
    approach_waypoints: 10
    approach_substeps: 10
    force_accel: 10.0
    directions:
    - - -1.0
      - 0.0
      - 0.0
    - - 1.0
      - 0.0
      - 0.0
    - - 0.0
      - -1.0
      - 0.0
    - - 0.0
      - 1.0
      - 0.0
    - - 0.0
      - 0.0
      - -1.0
    - - 0.0
      - 0.0
      - 1.0
    hold_checks: 10
    steps_per_check: 50
    max_displacement: 0.05
    max_rotation_deg: 15.0
    max_penetration: 0.01
    penetration_fail_value: 100.0
    contact_margin: 0.01
    contact_touch_dist: 0.002
synthesis:
  enabled: true
  types:
  - 1
  - 6
  - 7
  - 8
  - 11
  - 26
  n_inits: 8
  seed: 0
  synthesizer:
    fit:
      n_points: 64
      n_rolls: 8
      iterations: 25
      prune_after: 6
      prune_keep: 0.3
      max_step_t: 0.01
      max_step_r: 0.25
      damping: 1.0e-06
      max_d2: 0.001
      mean_dn2: 0.3
      max_dn2: 1.0
      skeleton_tol: 0.01
      qp_mu: 0.2
      qp_mu_t: 0.001
      qp_tol: 0.05
      check_batch: 64
    refine:
      outer: 20
      inner: 10
      k_normal: 500.0
      k_tangent: 100.0
      margin: 0.001
      timestep: 0.002
      early_tol: 0.0001
      min_outer: 8
      palm_gain: 4.0
      weld_torquescale: 10.0
      wrist_damping:
      - 100.0
      - 0.6
    pregrasp:
      margin: 0.04
      ramp_outer: 10
      outer: 20
      inner: 10
      check_every: 2
      clearance: 0.02
      joint_tol: 0.1
    fps_pool: 4
    max_penetration: 0.001
    joint_tol: 0.02
    touch: 0.002
    qp_mu: 0.6
    qp_mu_t: 0.02
    qp_tol: 0.02
    squeeze_force: 20.0
    label_force: 0.1
learning:
  enabled: true
  preset: demo
  methods:
  - nflow
  train_overrides:
    model: null
    batch_size: 64
    max_iter: 1500
    lr: null
    lr_min: null
    weight_decay: null
    grad_clip: null
    seed: null
    n_points: 512
    types: null
    balance: null
    held_out_fraction: null
    split_seed: null
    val_every: 250
    val_batches: 2
    ckpt_every: 250
    completion_checkpoint: null
  n_candidates: 100
  keep: 10
  mode: base
completion:
  enabled: true
  steps: 1200
  batch_size: 16
  lr: 0.001
  n_partial: 512
  n_complete: 2048
  seed: 0
  net: {}
stage1:
  enabled: true
  n_pred: 16
  candidates_factor: 10
  seed: 0
stage2:
  enabled: false
  selector:
    max_iter: 1000
    val_fraction: 0.0
  taus:
  - 0.5
  - 0.6
  - 0.7
  - 0.8
  - 0.9
  - 1.0
  - 1.1
  float32_tau_one: true
  operating_points: true
  val_fraction: 0.25
  tolerance: 2.0
  seed: 0
stage3:
  enabled: true
  n_retr: 10
  fill: jitter
  jitter: 0.25
  seed: 0
  fig5: false
  fig5_types: []
  bootstrap: 1000
execution:
  runner: process
  workers: 2
  dask_address: null
