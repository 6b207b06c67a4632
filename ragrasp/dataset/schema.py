"""The dataset store's schema: array names, dtypes, fill values and the grasp-type table.

Kept apart from the I/O code so that readers in other languages (or a future schema version) have
one place to look. Poses are stored as float64: the importers promise exact (1e-12) round trips
with DexGraspBench files, which float32 (about 1e-7 relative) would break; the cost is 232 bytes
per pose, small next to the point clouds.
"""

from __future__ import annotations

import re

import numpy as np

from ragrasp.errors import GraspRecordError
from ragrasp.hand.constants import JOINT_NAMES, POSE_DIM

#: Bump when the on-disk layout changes; readers refuse other versions (StoreError).
SCHEMA_VERSION = 1

POSE_FIELDS: tuple[str, ...] = ("pregrasp", "grasp", "squeeze")
POSE_DTYPE = np.dtype(np.float64)
POSE_LAYOUT = f"[wrist xyz (3), wrist quat w-x-y-z (4), 22 joints {' '.join(JOINT_NAMES)}] = {POSE_DIM}"

#: Per-grasp evaluator metrics (ragrasp.sim.evaluator columns): name -> (dtype, fill when not evaluated).
METRIC_FIELDS: dict[str, tuple[np.dtype, object]] = {
    "delta_pos": (np.dtype(np.float64), np.nan),
    "delta_angle": (np.dtype(np.float64), np.nan),
    "pd": (np.dtype(np.float64), np.nan),
    "spd": (np.dtype(np.float64), np.nan),
    "contact_num": (np.dtype(np.int32), -1),
    "contact_dist": (np.dtype(np.float64), np.nan),
    "cdc": (np.dtype(np.float64), np.nan),
}

#: Per-grasp arrays besides poses and metrics: name -> numpy dtype ("str" = vlen UTF-8 string array).
RECORD_FIELDS: dict[str, object] = {
    "type_id": np.dtype(np.int16),  # Dexonomy numbering 1-33, 0 = untyped (e.g. BODex / DGB imports)
    "record_id": "str",  # provenance: synth attempt id, or '<file>#<index>' of an import
    "source": "str",  # 'synth', 'model', 'import:<format>'
    "evaluated": np.dtype(bool),  # our evaluator ran on this grasp
    "success": np.dtype(bool),  # our evaluator's verdict (False when not evaluated)
    "source_success": np.dtype(np.int8),  # the source's own flag: 1 / 0, -1 = none
    "fail_stage": "str",  # evaluator fail stage, '' when it passed or was not evaluated
}

#: Arrays of the `rejected` sub-group (records that did not make it, with the stage and why).
REJECTED_FIELDS: dict[str, object] = {
    "record_id": "str",
    "type_id": np.dtype(np.int16),
    "stage": "str",  # e.g. 'fit', 'refine', 'eval' (synthesizer) or 'import'
    "reason": "str",  # short code, e.g. 'joint_limits', 'penetration', 'non_finite'
    "detail": "str",  # human-readable detail ('' when none)
}

SOURCE_PATTERN = re.compile(r"^(synth|model|import:[a-z0-9_]+)$")

UNTYPED = 0

#: Dexonomy / Feix GRASP taxonomy numbering (eval_protocol.md section 4), spelled like the
#: Dexonomy template folders ('1_Large_Diameter'), including their 'Extensior_Type' typo.
TYPE_NAMES: dict[int, str] = {
    1: "Large_Diameter", 2: "Small_Diameter", 3: "Medium_Wrap", 4: "Adducted_Thumb", 5: "Light_Tool",
    6: "Prismatic_4_Finger", 7: "Prismatic_3_Finger", 8: "Prismatic_2_Finger", 9: "Palmar_Pinch",
    10: "Power_Disk", 11: "Power_Sphere", 12: "Precision_Disk", 13: "Precision_Sphere", 14: "Tripod",
    15: "Fixed_Hook", 16: "Lateral", 17: "Index_Finger_Extension", 18: "Extensior_Type", 19: "Distal",
    20: "Writing_Tripod", 21: "Tripod_Variation", 22: "Parallel_Extension", 23: "Adduction_Grip",
    24: "Tip_Pinch", 25: "Lateral_Tripod", 26: "Sphere_4_Finger", 27: "Quadpod", 28: "Sphere_3_Finger",
    29: "Stick", 30: "Palmar", 31: "Ring", 32: "Ventral", 33: "Inferior_Pincer",
}  # fmt: skip

_BY_NAME = {name.lower(): tid for tid, name in TYPE_NAMES.items()}
_FOLDER = re.compile(r"^(\d+)_(.+)$")


def type_name(type_id: int) -> str:
    """'Large_Diameter' for 1, 'untyped' for 0; ValueError for anything else."""
    if int(type_id) == UNTYPED:
        return "untyped"
    try:
        return TYPE_NAMES[int(type_id)]
    except KeyError:
        raise ValueError(f"grasp type id {type_id} is not in 0-33 (0 = untyped)") from None


def type_folder(type_id: int) -> str:
    """Dexonomy's template folder name, e.g. '1_Large_Diameter'."""
    return f"{int(type_id)}_{type_name(type_id)}"


def parse_type(label: str) -> int | None:
    """Type id of a Dexonomy folder/template name ('1_Large_Diameter', 'Large_Diameter', '14').

    Like DexLearn, the leading number wins when present; None when the label is not a known type.
    """
    label = str(label).strip()
    if label.isdigit():
        tid = int(label)
        return tid if tid in TYPE_NAMES else None
    m = _FOLDER.match(label)
    if m:
        tid = int(m.group(1))
        return tid if tid in TYPE_NAMES else None
    return _BY_NAME.get(label.lower())


def check_type_ids(type_ids: np.ndarray, where: str) -> np.ndarray:
    """`type_ids` as int16, or GraspRecordError naming the first id outside 0-33."""
    arr = np.asarray(type_ids).astype(np.int64).reshape(-1)
    bad = (arr < 0) | (arr > max(TYPE_NAMES))
    if bad.any():
        raise GraspRecordError(f"{where}: grasp type id {int(arr[np.argmax(bad)])} is not in 0-33 (0 = untyped)")
    return arr.astype(np.int16)
