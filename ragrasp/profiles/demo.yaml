# demo: the demo object set: 54 procedural objects x 4 scales = 216 object x scale scenes.
name: demo
objects:
  source: procedural
  n_objects: 54
  seed: 0
  scales: [0.06, 0.08, 0.10, 0.12]
perception:
  n_views: 4
  n_points: 4096
  backend: auto
builtin_grasps:
  per_scene: 8
  seed: 0
evaluation:
  workers: 2
  grasps_per_task: 32
synthesis:
  n_inits: 8
  seed: 0
learning:
  preset: demo
  methods: [nflow, diffusion]
