"""Where the MJCF files are: inside the installed wheel, or the repository's top-level assets/."""

from __future__ import annotations

from pathlib import Path

__all__ = ["asset_dir", "asset_path"]

_PKG = Path(__file__).resolve().parent


def asset_dir() -> Path:
    """The folder holding the MJCF assets.

    A wheel built by ``pip install .`` carries them as ``quadsmc_gym/assets/``; a source checkout
    or an editable install reads the repository's ``assets/`` beside the package.
    """
    for candidate in (_PKG / "assets", _PKG.parent / "assets"):
        if (candidate / "s500.xml").is_file():
            return candidate
    raise FileNotFoundError(
        f"quadsmc_gym assets not found in {_PKG / 'assets'} or {_PKG.parent / 'assets'}; "
        "reinstall the package (pip install .)"
    )


def asset_path(name: str) -> Path:
    """Path of one asset file, e.g. ``asset_path("s500.xml")``."""
    p = asset_dir() / name
    if not p.is_file():
        known = sorted(x.name for x in asset_dir().iterdir())
        raise FileNotFoundError(f"no asset {name!r}; known: {known}")
    return p
