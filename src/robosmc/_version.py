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


NOT_INSTALLED = "not installed"
# The libraries a run's numbers depend on: the name in results -> its distribution names
# (Pinocchio's PyPI wheel is "pin", conda-forge's "pinocchio") and its import name.
DEPENDENCIES: dict[str, tuple[tuple[str, ...], str]] = {
    "numpy": (("numpy",), "numpy"),
    "numba": (("numba",), "numba"),
    "pinocchio": (("pin", "pinocchio"), "pinocchio"),
    "mujoco": (("mujoco",), "mujoco"),
}


def _dependency_version(dists: tuple[str, ...], module: str) -> str:
    for dist in dists:
        try:
            return version(dist)
        except PackageNotFoundError:
            continue
    import importlib.util
    import sys

    loaded = sys.modules.get(module)
    if loaded is not None and isinstance(getattr(loaded, "__version__", None), str):
        return loaded.__version__
    try:
        found = importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a parent that fails to import, a None spec
        found = False
    return "installed, version unknown" if found else NOT_INSTALLED


def dependency_versions() -> dict[str, str]:
    """The versions of robosmc, Python and the libraries its numbers depend on.

    Read from the installed package metadata (:func:`importlib.metadata.version`), so
    nothing is imported for it; a library that is not installed is ``"not installed"``.

    Returns
    -------
    dict
        ``robosmc``, ``python``, ``numpy``, ``numba``, ``pinocchio``, ``mujoco`` -> version.
    """
    import platform

    out = {"robosmc": package_version(), "python": platform.python_version()}
    out.update({name: _dependency_version(*spec) for name, spec in DEPENDENCIES.items()})
    return out
