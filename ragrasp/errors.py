"""One error tree for ragrasp.

Every error a user can trigger with bad input derives from `RagraspError`, and also from the
builtin that fits (ValueError, FileNotFoundError, KeyError) so generic handlers keep working.
Messages name the offending record, file or field and what was expected.
"""

from __future__ import annotations


class RagraspError(Exception):
    """Root of all ragrasp errors."""


class ConfigError(RagraspError, ValueError):
    """A profile or configuration value is invalid (unknown key, wrong type, out of range)."""


class InvalidPoseError(RagraspError, ValueError):
    """A hand pose vector is malformed: wrong shape, non-finite numbers, zero quaternion."""


class ObjectError(RagraspError, ValueError):
    """An object mesh could not be loaded or normalised (empty, non-finite, zero volume, unreadable)."""


class UnknownObjectError(RagraspError, KeyError):
    """A grasp record refers to an object id that is not in the object set."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else ""


class GraspRecordError(RagraspError, ValueError):
    """A grasp file or record is malformed (missing key, wrong shape, NaN)."""


class StoreError(RagraspError, ValueError):
    """An artifact in storage/ is incomplete, of an unknown schema version, or inconsistent."""


class AssetNotFoundError(RagraspError, FileNotFoundError):
    """A required asset (e.g. the gymnasium-robotics Shadow Hand files) is not installed."""


class RecordFormatError(GraspRecordError):
    """A malformed grasp file or record of a peer format (DexGraspBench, Dexonomy, BODex).

    `file`, `key` and `index` say where; `reason` is a short code for import reports and yield
    tables ('unreadable', 'missing_key', 'bad_shape', 'non_finite', 'bad_value', 'joint_limits', ...).
    """

    def __init__(self, file, key: str | None, reason: str, message: str, index: int | None = None):
        self.file, self.key, self.reason, self.index = str(file), key, reason, index
        where = f"{file}" + (f", key '{key}'" if key else "") + (f", record {index}" if index is not None else "")
        super().__init__(f"{where}: {message}")


class ImportSourceError(GraspRecordError):
    """An import source as a whole is unusable: missing, empty, or every file in it is corrupt."""


def one_line(exc: BaseException) -> str:
    """Errors print as one line (pydantic/config messages can span several)."""
    return " | ".join(line.strip() for line in str(exc).splitlines() if line.strip())
