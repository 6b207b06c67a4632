# full: the pybullet random_urdfs set (needs `pip install pybullet==3.2.7`), all four scales.
name: full
objects:
  source: pybullet_random_urdfs
  scales: [0.06, 0.08, 0.10, 0.12]
perception:
  n_views: 4
  n_points: 4096
builtin_grasps:
  per_scene: 8
evaluation:
  workers: 2
  grasps_per_task: 64
synthesis:
  n_inits: 8
learning:
  preset: full
