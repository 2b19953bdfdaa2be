"""The configs shipped with flexrt: ``config/`` of the checkout, installed with the package.

``flexrt/config/shipped`` is a link to the checkout's ``config/`` folder, so that the same files are package data
of a wheel (``pip install .``): an installed flexrt finds them in its own package, a checkout in its tree. The
folder keeps its layout (``default.yaml`` beside the configs that extend it, the drive profiles in ``drives/``),
so that ``extends:`` and ``drive.profile`` resolve the same in both, and in the folder ``flexrt init`` copies them
to (:func:`copy_shipped`).
"""

from __future__ import annotations

import shutil
from pathlib import Path

from flexrt.errors import ConfigError

SHIPPED = Path(__file__).with_name("shipped")
PATTERNS = ("*.yaml", "drives/*.yaml")  # what is shipped (pyproject.toml's package-data says the same)


def shipped_dir() -> Path:
    """The folder of the shipped configs; ConfigError if this installation has none."""
    if not (SHIPPED / "default.yaml").is_file():
        raise ConfigError(f"the shipped configs are missing from this installation ({SHIPPED})")
    return SHIPPED


def shipped_files() -> list[Path]:
    """Every shipped config, relative to :func:`shipped_dir`, sorted."""
    root = shipped_dir()
    return sorted(p.relative_to(root) for pattern in PATTERNS for p in root.glob(pattern) if p.is_file())


def copy_shipped(dest: Path, *, force: bool = False) -> list[Path]:
    """Copy every shipped config into ``dest`` (made if missing), in the same layout; returns the files written.
    Refuses (ConfigError, nothing written) when one of them exists there already, unless ``force``."""
    root, files = shipped_dir(), shipped_files()
    if dest.exists() and not dest.is_dir():
        raise ConfigError(f"{dest}: exists and is not a folder")
    if not force:
        clash = next((f for f in files if (dest / f).exists()), None)
        if clash is not None:
            raise ConfigError(f"{dest / clash}: exists already (--force overwrites the shipped configs there)")
    written = []
    for f in files:
        target = dest / f
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(root / f, target)
        except OSError as e:
            raise ConfigError(f"{target}: cannot write ({e.strerror or e})") from None
        written.append(target)
    return written
