"""Small studies and the files they read, for the tests (imported by them: ``tests`` is on
the path).

``write_study`` writes a study file of two laws on a 0.05 s horizon, a grid of K1 and random
masses (or, with a ``[tune]`` table, no grid); ``filled`` fills a study folder with made-up
results through the store's own writer (valid files: right fingerprint, rows, checksum), so
that a folder's checks need no simulation. ``STUDY`` is a study of one law as a dict,
``STUDY_TOML`` the same as a file; ``URDF`` a two-link arm whose masses and inertias are
filled in by ``str.format`` (``GOOD``: a sound arm).
"""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np

from robosmc.studies.store import ChunkStore, open_study_folder

_STUDY = """
[study]
name = "{name}"
controllers = {controllers}
seed = 7
{base}
[base]
sim.t_final = 0.05

{grid}
[random]
samples = {samples}
mass_scale = {{ low = 0.8, high = 1.25 }}
{tune}"""

TUNE = """
[tune]
controller = "smc"
generations = 1
population = 2
held_out = 1
[tune.gains]
k2 = [0.5, 20.0]
"""


def write_study(
    folder: Path,
    name: str = "s",
    *,
    controllers=("smc", "stismc"),
    samples: int = 3,
    base: str = "",
    tune: str = "",
) -> Path:
    """Write the study file ``folder/name.toml`` and return its path.

    Parameters
    ----------
    folder : Path
        Where the file goes (made if missing).
    name : str
        The study's name, and the file's.
    controllers : sequence of str
        The laws, in their order.
    samples : int
        The random draws of the masses per grid point.
    base : str
        A line for the ``[study]`` table, e.g. ``base = "tuned.toml"``.
    tune : str
        A ``[tune]`` table (``TUNE``); a tune study has no grid.
    """
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.toml"
    text = _STUDY.format(
        name=name,
        controllers=json.dumps(list(controllers)),
        samples=samples,
        base=base,
        tune=tune,
        grid="" if tune else "[grid]\ncontroller.k1 = [1.0, 2.0]\n",
    )
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def fake_result(n_rows: int, offset: float = 0.0) -> dict:
    """A chunk's results for ``n_rows`` rows, made up: ``rms`` counts up from ``offset``."""
    return {
        "metrics": {"rms": offset + np.arange(2.0 * n_rows).reshape(n_rows, 2)},
        "status": np.zeros(n_rows, dtype=int),
        "t_stop": np.full(n_rows, np.nan),
        "reasons": [None] * n_rows,
    }


def filled(spec, out: Path, chunk: int = 4) -> ChunkStore:
    """A study folder holding every row of ``spec`` (made-up results, valid files)."""
    with open_study_folder(spec, out) as store:
        for a in range(0, spec.n_rows, chunk):
            b = min(a + chunk, spec.n_rows)
            store.write_chunk(a, b, fake_result(b - a, a))
    return store


# A study of one law, 24 samples of the masses: as a dict, and as a file.
STUDY = {
    "study": {"name": "hostile", "controllers": ["smc"], "seed": 1},
    "base": {"sim": {"t_final": 0.05}},
    "random": {"samples": 24, "mass_scale": {"low": 0.8, "high": 1.2}},
}
STUDY_TOML = """
[study]
name = "hostile"
controllers = ["smc"]
seed = 1
[base]
sim.t_final = 0.05
[random]
samples = 24
mass_scale = { low = 0.8, high = 1.2 }
"""

URDF = """<?xml version="1.0"?>
<robot name="hostile">
  <link name="base"/>
  <joint name="joint1" type="revolute">
    <parent link="base"/><child link="link1"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="100" velocity="10"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0"/><mass value="{m1}"/>
      <inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/><origin xyz="1 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="100" velocity="10"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.5 0 0"/><mass value="{m2}"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
  </link>
</robot>
"""
GOOD = {"m1": 1.0, "m2": 1.0, "ixx": 0.01, "iyy": 0.01, "izz": 0.01}
