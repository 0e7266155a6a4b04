"""The registry of control laws and the one dispatch the simulator calls.

Every law is a pair of pure kernels on the tracking error, robot-free (DESIGN.md)::

    <law>_init(P, e, de, z)                        # state z at the first sample
    <law>_step(P, z, e, de, dt, w, z_next, aux)    # w, z_next and aux = [s, d_hat]

``P`` is the packed gain array (n, P) of the law's :class:`~robosmc.control.gains.Gains`,
``z`` its state (n, STATE_WIDTH). The torque follows from the nominal inverse dynamics,
``tau = M0 (ddq_ref + w) + C0 dq + G0``.
"""

from __future__ import annotations

from robosmc._jit import jitable_literal
from robosmc.control.ctc import CTCGains, ctc_init, ctc_step
from robosmc.control.gains import Gains
from robosmc.control.ntsmc import NTSMCGains, ntsmc_init, ntsmc_step
from robosmc.control.smc import SMCGains, smc_init, smc_step
from robosmc.control.stismc import STISMCGains, stismc_init, stismc_step

LAW_CTC, LAW_SMC, LAW_NTSMC, LAW_STISMC = 0, 1, 2, 3
STATE_WIDTH = 3
AUX_S, AUX_D_HAT = 0, 1

LAWS: dict[str, tuple[int, type[Gains], str]] = {
    "ctc": (LAW_CTC, CTCGains, "computed torque control"),
    "smc": (LAW_SMC, SMCGains, "boundary-layer sliding mode control"),
    "ntsmc": (LAW_NTSMC, NTSMCGains, "nonsingular terminal sliding mode control"),
    "stismc": (LAW_STISMC, STISMCGains, "super-twisting integral sliding mode control (proposed)"),
}
LAW_NAMES: tuple[str, ...] = tuple(LAWS)
# Which laws record a sliding variable s and a disturbance estimate d_hat.
HAS_SLIDING_VARIABLE = {"ctc": False, "smc": True, "ntsmc": True, "stismc": True}
HAS_ESTIMATE = {"ctc": False, "smc": False, "ntsmc": False, "stismc": True}


def law_id(name: str) -> int:
    """The kernel id of the law called ``name``."""
    return LAWS[name][0]


def gains_class(name: str) -> type[Gains]:
    """The gain dataclass of the law called ``name``."""
    return LAWS[name][1]


def default_gains(name: str) -> Gains:
    """The paper's gains for ``name``."""
    return LAWS[name][1]()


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
