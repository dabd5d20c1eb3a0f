"""The package version, read from its one source: ``[project] version`` in pyproject.toml.

In a source checkout (``pip install -e .`` included) the ``pyproject.toml`` beside the package is read,
so the version never lags behind an edit; an installed wheel has no ``pyproject.toml`` and reads its
own metadata (which the build took from the same field).
"""

from __future__ import annotations

import re
from importlib import metadata
from pathlib import Path

DISTRIBUTION = "robosuite_peg"
UNKNOWN = "0+unknown"


def _from_pyproject(path: Path) -> str | None:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError:
        return None
    try:
        import tomllib  # Python >= 3.11
    except ModuleNotFoundError:  # Python 3.10: the one field we need, by pattern
        section = re.search(r"^\[project\]\s*$(.*?)(?=^\[|\Z)", text, re.M | re.S)
        match = section and re.search(r'^version\s*=\s*"([^"]+)"', section.group(1), re.M)
        name = section and re.search(r'^name\s*=\s*"([^"]+)"', section.group(1), re.M)
        ok = match and name and name.group(1).replace("-", "_") == DISTRIBUTION
        return match.group(1) if ok else None
    project = tomllib.loads(text).get("project", {})
    if str(project.get("name", "")).replace("-", "_") != DISTRIBUTION:
        return None
    return project.get("version")


def get_version() -> str:
    """The version of this copy of robosuite_peg (``"0+unknown"`` when neither source is there)."""
    source = _from_pyproject(Path(__file__).resolve().parent.parent / "pyproject.toml")
    if source:
        return source
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return UNKNOWN


__version__ = get_version()
