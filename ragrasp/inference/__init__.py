"""Inference on a user's object (`ragrasp grasp`): no Prefect, one trained run, one object.

- `inputs`: mesh / captured cloud -> validated object in our frame (one-line errors, nothing written);
- `runs`: which trained run (explicit, or the most capable one in storage);
- `pipeline`: completion -> type choice (DAS / --type / --types) -> GAI sampling -> top-k,
  tabletop filter, optional MuJoCo verification;
- `outputs`: Parquet/NPZ + DexGraspBench layout, PNG contact sheet, one-screen summary;
- `cli`: the argparse sub-command;
- `serve`: the same request over local HTTP with the run loaded once (`ragrasp serve`).

Nothing is imported here: `ragrasp --help` registers `cli` without loading torch or trimesh, so
import from the defining modules.
"""
