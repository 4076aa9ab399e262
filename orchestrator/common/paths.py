"""Where things live in the repository and in its build output."""

from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
BUILD_DIR = REPO_ROOT / "build"
FMU_DIR = BUILD_DIR / "fmus"
MODELS_DIR = REPO_ROOT / "fmus" / "models"

FMI_VERSIONS = ("2", "3")


def fmu_path(model: str, fmi_version: str = "2") -> Path:
    """Path of a built model FMU (``build/fmus/fmi<version>/<model>.fmu``)."""
    if fmi_version not in FMI_VERSIONS:
        raise ValueError(f"unknown FMI version {fmi_version!r}; expected one of {FMI_VERSIONS}")
    path = FMU_DIR / f"fmi{fmi_version}" / f"{model}.fmu"
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist; build it with `exo build fmus`")
    return path


FILE_NAME_RULE = "no '/', '\\', NUL, not '.' or '..'"


def plain_file_name(name: object) -> bool:
    """``name`` is one plain file name: joined to a folder, it names a file in that folder
    (no directory separator, no NUL, not ``.`` or ``..``)."""
    return (isinstance(name, str) and name not in ("", ".", "..")
            and not any(c in name for c in ("/", "\\", "\0")))
