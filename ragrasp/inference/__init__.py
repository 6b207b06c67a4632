"""Inference on a user's object (`ragrasp grasp`): no Prefect, one trained run, one object.

- `inputs`: mesh / captured cloud -> validated object in our frame (one-line errors, nothing written);
- `runs`: which trained run (explicit, or the most capable one in storage);
- `pipeline`: completion -> type choice (DAS / --type / --types) -> GAI sampling -> top-k,
  tabletop filter, optional MuJoCo verification;
- `outputs`: Parquet/NPZ + DexGraspBench layout, PNG contact sheet, one-screen summary;
- `cli`: the argparse sub-command.
"""

from ragrasp.inference.inputs import InputError, UserObject, load_user_object
from ragrasp.inference.pipeline import GraspRequest, GraspResult, grasp_object, load_trained
from ragrasp.inference.runs import TrainedRun, find_runs, resolve_run

__all__ = ["GraspRequest", "GraspResult", "InputError", "TrainedRun", "UserObject", "find_runs", "grasp_object",
           "load_trained", "load_user_object", "resolve_run"]
