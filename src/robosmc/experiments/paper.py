"""The paper's experiment (docs/model.md §6): its scenario, and the four-law, two-start grid."""

from __future__ import annotations

from importlib import resources

from robosmc.config import Scenario, load_scenario, with_overrides
from robosmc.control.laws import LAW_NAMES

FIGURE_START = (1.0, 1.5)  # q(0) of the paper's figures
TABLE_START = (0.2, 2.0)  # q(0) of Table 2's caption (on the trajectory, docs/model.md §2)
PAPER_STARTS = (FIGURE_START, TABLE_START)
PAPER_CONTROLLERS = LAW_NAMES


def paper_toml_path():
    """Path of the shipped ``paper.toml``."""
    return resources.files("robosmc.experiments") / "paper.toml"


def paper_scenario(
    controller: str = "stismc",
    q0: tuple[float, float] = FIGURE_START,
    model: str = "physical",
) -> Scenario:
    """The paper's scenario for one law and one start, with the paper's gains.

    Parameters
    ----------
    controller : {"ctc", "smc", "ntsmc", "stismc"}
        The law; its gains are the paper's (docs/model.md §3).
    q0 : (float, float)
        Initial joint positions [rad]; dq(0) = 0.
    model : {"physical", "paper_literal"}
        Which reading of eq. 17 the plant and the nominal model use.

    Examples
    --------
    >>> sc = paper_scenario("smc", q0=(0.2, 2.0))
    >>> sc.controller.gains.alpha, sc.initial.q0
    (6.0, (0.2, 2.0))
    """
    with resources.as_file(paper_toml_path()) as path:
        base = load_scenario(path)
    return with_overrides(
        base,
        {
            "name": f"paper-{controller}",
            "controller.name": controller,
            "initial.q0": list(q0),
            "robot.model": model,
        },
    )
