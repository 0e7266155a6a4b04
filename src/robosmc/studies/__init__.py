"""Robustness studies at scale: Monte Carlo, parameter grids and gain tuning on Dask.

A *study file* (TOML) names a base scenario, the controllers, a grid over dotted parameter
paths and/or random sampling of the model's uncertainty, each sample seeded from
:class:`numpy.random.SeedSequence` (:mod:`robosmc.studies.spec`). ``robosmc sweep`` splits
its rows into chunks that the batched engine runs on Dask workers
(:mod:`robosmc.studies.run`) and writes each finished chunk to a Parquet store at once
(:mod:`robosmc.studies.store`), so an interrupted study resumes where it stopped; a summary
with tables and figures closes it (:mod:`robosmc.studies.summary`). ``robosmc tune`` runs
CMA-ES over a controller's gains (:mod:`robosmc.studies.tune`).

Only the standard library and robosmc are imported here; Dask, pyarrow and cmaes are
imported by the functions that need them (``pip install robosmc[studies]``).
"""

from robosmc.studies.spec import StudySpec, load_study, study_from_dict

__all__ = ["StudySpec", "load_study", "study_from_dict"]
