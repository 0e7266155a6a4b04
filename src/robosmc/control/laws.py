"""The registry of control laws and the one dispatch the simulator calls.

Every law is a pair of pure kernels on the tracking error, robot-free (DESIGN.md)::

    <law>_init(P, e, de, z)                        # state z at the first sample
    <law>_step(P, z, e, de, dt, w, z_next, aux)    # w, z_next and aux = [s, d_hat]

``P`` is the packed gain array (n, P) of the law's :class:`~robosmc.control.gains.Gains`,
``z`` its state (n, STATE_WIDTH). The torque follows from the nominal inverse dynamics,
``tau = M0 (ddq_ref + w) + C0 dq + G0``.
"""

from __future__ import annotations

from dataclasses import dataclass

from robosmc._jit import jitable_literal
from robosmc.control.ctc import CTCGains, ctc_init, ctc_step
from robosmc.control.gains import Gains
from robosmc.control.ntsmc import NTSMCGains, ntsmc_init, ntsmc_step
from robosmc.control.smc import SMCGains, smc_init, smc_step
from robosmc.control.stismc import Z_DE0, STISMCGains, stismc_init, stismc_step

LAW_CTC, LAW_SMC, LAW_NTSMC, LAW_STISMC = 0, 1, 2, 3
AUX_S, AUX_D_HAT = 0, 1


@dataclass(frozen=True)
class Law:
    """Everything the package knows about one control law, in one place (docs/model.md §3).

    Attributes
    ----------
    name : str
        The name in scenario files and on the command line, e.g. ``"stismc"``.
    label : str
        The short name in tables and figures, e.g. ``"ST-ISMC"``.
    description : str
        What the law is, in words.
    id : int
        The kernel id :func:`law_init` and :func:`law_step` dispatch on.
    gains_class : type of Gains
        Its gain dataclass; the defaults are the paper's gains.
    has_sliding_variable : bool
        Whether it records a sliding variable ``s``.
    has_estimate : bool
        Whether it records a disturbance estimate ``d_hat``.
    state_width : int
        Columns of the per-joint state ``z`` it uses (0 for a static law).
    proposed : bool
        Whether it is the paper's proposed law.
    """

    name: str
    label: str
    description: str
    id: int
    gains_class: type[Gains]
    has_sliding_variable: bool
    has_estimate: bool
    state_width: int
    proposed: bool = False

    @property
    def display_label(self) -> str:
        """The label of the figures' legends, e.g. ``"ST-ISMC (proposed)"``."""
        return f"{self.label} (proposed)" if self.proposed else self.label


LAW_RECORDS: tuple[Law, ...] = (
    Law("ctc", "CTC", "computed torque control", LAW_CTC, CTCGains, False, False, 0),
    Law("smc", "SMC", "boundary-layer sliding mode control", LAW_SMC, SMCGains, True, False, 0),
    Law(
        "ntsmc",
        "NTSMC",
        "nonsingular terminal sliding mode control",
        LAW_NTSMC,
        NTSMCGains,
        True,
        False,
        0,
    ),
    Law(
        "stismc",
        "ST-ISMC",
        "super-twisting integral sliding mode control (proposed)",
        LAW_STISMC,
        STISMCGains,
        True,
        True,
        Z_DE0 + 1,
        proposed=True,
    ),
)
LAWS: dict[str, Law] = {law.name: law for law in LAW_RECORDS}

# Views derived from the records (no second copy of any fact).
LAW_NAMES: tuple[str, ...] = tuple(LAWS)
PROPOSED_LAW: str = next(law.name for law in LAW_RECORDS if law.proposed)
HAS_SLIDING_VARIABLE: dict[str, bool] = {n: law.has_sliding_variable for n, law in LAWS.items()}
HAS_ESTIMATE: dict[str, bool] = {n: law.has_estimate for n, law in LAWS.items()}
STATE_WIDTH: int = max(1, *(law.state_width for law in LAW_RECORDS))


def law(name: str) -> Law:
    """The record of the law called ``name`` (KeyError for an unknown name)."""
    return LAWS[name]


def law_id(name: str) -> int:
    """The kernel id of the law called ``name``."""
    return LAWS[name].id


def gains_class(name: str) -> type[Gains]:
    """The gain dataclass of the law called ``name``."""
    return LAWS[name].gains_class


def default_gains(name: str) -> Gains:
    """The paper's gains for ``name``."""
    return LAWS[name].gains_class()


def label_of(name: str) -> str:
    """The short label of a law in tables (e.g. ``"ST-ISMC"``); an unknown name as is."""
    return LAWS[name].label if name in LAWS else name


@jitable_literal
def law_init(law, P, e, de, z):
    """Initialise the state ``z`` of law ``law`` from the first measured error."""
    if law == LAW_CTC:
        ctc_init(P, e, de, z)
    elif law == LAW_SMC:
        smc_init(P, e, de, z)
    elif law == LAW_NTSMC:
        ntsmc_init(P, e, de, z)
    else:
        stismc_init(P, e, de, z)


@jitable_literal
def law_step(law, P, z, e, de, dt, w, z_next, aux):
    """One control sample of law ``law``: the outer command ``w`` and the next state."""
    if law == LAW_CTC:
        ctc_step(P, z, e, de, dt, w, z_next, aux)
    elif law == LAW_SMC:
        smc_step(P, z, e, de, dt, w, z_next, aux)
    elif law == LAW_NTSMC:
        ntsmc_step(P, z, e, de, dt, w, z_next, aux)
    else:
        stismc_step(P, z, e, de, dt, w, z_next, aux)


@jitable_literal
def law_sample(
    law,
    P,
    first,
    t_control,
    qm,
    dqm,
    q_ref,
    dq_ref,
    ddq_ref,
    e,
    de,
    w,
    z_now,
    z_next,
    aux,
    ddq_cmd,
):
    """The law's part of one control sample (docs/model.md §3.1, §4), for every driver.

    From the measurement ``qm``, ``dqm`` and the reference: the errors ``e = qm - q_ref``,
    ``de = dqm - dq_ref``; the law's state started by :func:`law_init` at the ``first``
    sample; one :func:`law_step` over the control period ``t_control``, its next state
    copied into ``z_now``; the acceleration command ``ddq_cmd = ddq_ref + w``, which the
    nominal inverse dynamics then turns into torque. Called by the simulator's loop
    (:func:`robosmc.sim.loop.advance`) and by :class:`robosmc.Controller`.
    """
    for i in range(e.shape[0]):
        e[i] = qm[i] - q_ref[i]
        de[i] = dqm[i] - dq_ref[i]
    if first:
        law_init(law, P, e, de, z_now)
    law_step(law, P, z_now, e, de, t_control, w, z_next, aux)
    for i in range(e.shape[0]):
        for c in range(z_now.shape[1]):
            z_now[i, c] = z_next[i, c]
        ddq_cmd[i] = ddq_ref[i] + w[i]
