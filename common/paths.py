"""Where the shipped configuration lives: found once, through the installed ``config`` package; and
how a path to it is written into a generated file so that the file does not depend on the checkout."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

CONFIG_DIR = Path(str(files("config")))


def config_file(name: str) -> Path:
    """Path of a shipped configuration file, e.g. ``config_file("bus.yaml")``."""
    return CONFIG_DIR / name


def portable_path(path: str | Path) -> str:
    """``path`` as written into an artifact: relative to the folder holding ``config/`` when it is
    inside it (the same bytes in every checkout), else absolute."""
    p = Path(path).resolve()
    try:
        return str(p.relative_to(CONFIG_DIR.parent))
    except ValueError:
        return str(p)


def resolve_portable(path: str | Path) -> Path:
    """The file a ``portable_path`` names (a relative one is under the folder holding ``config/``)."""
    p = Path(path)
    return p if p.is_absolute() else CONFIG_DIR.parent / p
