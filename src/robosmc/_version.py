"""The package's version, from one place: the installed package metadata."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

DIST_NAME = "robosmc"


def package_version() -> str:
    """The version of the installed ``robosmc`` distribution (its ``pyproject.toml``).

    Returns
    -------
    str
        E.g. ``"0.1.0"``; ``"0+unknown"`` when the package runs from a source tree that
        was never installed.
    """
    try:
        return version(DIST_NAME)
    except PackageNotFoundError:  # pragma: no cover - only in an uninstalled source tree
        return "0+unknown"
