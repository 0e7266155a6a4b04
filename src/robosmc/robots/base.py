"""The RobotModel protocol: the one door through which a robot enters robosmc.

Controllers never see a robot; they emit an acceleration command ``w`` and the simulator
turns it into torque through :meth:`RobotModel.inverse_dynamics` on the *nominal* model,
while the plant advances through :meth:`RobotModel.forward_dynamics` on the *true* model.

Sign convention (docs/model.md §1, paper eq. 1)::

    M(q) ddq + C(q, dq) dq + G(q) = tau + tau_ext
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@runtime_checkable
class RobotModel(Protocol):
    """What every robot model provides (analytic two-link arm, URDF robots, ...).

    All vectors have size ``n`` (the number of degrees of freedom); matrices are ``(n, n)``.
    Methods return new arrays and never mutate their inputs.
    """

    @property
    def n(self) -> int:
        """Number of degrees of freedom."""
        ...

    def mass_matrix(self, q: Array) -> Array:
        """Joint-space inertia matrix ``M(q)`` (size n x n), symmetric positive definite."""
        ...

    def coriolis_matrix(self, q: Array, dq: Array) -> Array:
        """Coriolis/centripetal matrix ``C(q, dq)`` (size n x n)."""
        ...

    def gravity_torque(self, q: Array) -> Array:
        """Gravity torque ``G(q)`` (size n)."""
        ...

    def bias_torque(self, q: Array, dq: Array) -> Array:
        """``C(q, dq) dq + G(q)`` (size n) = ``inverse_dynamics(q, dq, 0)``."""
        ...

    def inverse_dynamics(self, q: Array, dq: Array, ddq: Array) -> Array:
        """Torque ``tau = M ddq + C dq + G`` (size n) that produces ``ddq``."""
        ...

    def forward_dynamics(self, q: Array, dq: Array, tau: Array) -> Array:
        """Acceleration ``ddq = M^-1 (tau - C dq - G)`` (size n) under torque ``tau``."""
        ...


def file_stamp(path: Any) -> tuple:
    """``(inode, size, mtime)`` of a file, for the keys of the model caches: an edited file
    is loaded again, not served from the cache of a long-lived process (a Dask worker)."""
    import os

    try:
        st = os.stat(path) if path else None
    except (OSError, ValueError, TypeError):
        return ()
    return () if st is None else (st.st_ino, st.st_size, st.st_mtime_ns)
