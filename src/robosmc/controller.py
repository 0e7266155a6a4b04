"""The control law of a scenario as an object that someone else's loop steps.

:class:`Controller` runs the control sample of the sampled-data loop (docs/model.md §3, §4,
§7) on measurements handed to it, at the times handed to it: a real robot's fixed-rate
loop, a MuJoCo plant, a test harness. It types none of the maths again, nor a kernel: the
sample is the engine's (:mod:`robosmc.sim.control_step`), a small kernel,
:func:`~robosmc.sim.control_step.controller_sample`, that calls the very functions
:func:`robosmc.sim.loop.advance` calls at a control sample (the dq estimator, the
reference, the law, the analytic arm's inverse dynamics, the torque limit), and a second
one, :func:`~robosmc.sim.control_step.controller_torque`, that ends a sample whose nominal
inverse dynamics ran outside (``pinocchio.rnea``, a robot's ``inverse_dynamics_into``).
Their buffers, and the sample run from Python, are a
:class:`~robosmc.sim.control_step.ControlStep`, the one the MuJoCo loop
(:mod:`robosmc.sim.mujoco_loop`) steps too. The controller, a layer above the engine,
checks what it is handed, names what it refuses, and shows the sample's results.

Which stages are the controller's (:func:`~robosmc.sim.control_step.split_stages`,
docs/controller.md):

* the controller's: the reference, the law and its states, the nominal model, the control
  period (the law's integrators advance by ``control_every · dt`` per step), the dq
  estimator (``sensing.dq_estimator``) and the torque limit (``sim.tau_max``);
* the sensor's: measurement noise (``[noise]``), encoder quantization
  (``sensing.encoder_counts``), measurement delay (``sensing.delay``);
* the plant's: the true robot, the external torque (``[disturbance]``), friction
  (``[friction]``), and the actuator: transport delay, motor lag (``actuation.motor_tc``,
  formerly ``sim.tau_filter_tc``), rate limit.

Stepped against the project's own plant (RK4 under the zero-order hold on the scenario's
grid, the sensor's and the actuator's stages of the split around it), the
torques and the trajectory equal :func:`robosmc.simulate`'s to 1e-12 for every law
(``tests/test_controller.py``). One combination does not split exactly: a motor lag with a
torque limit that binds, which the simulator applies to the lagged torque and the
controller to its command (docs/controller.md).
"""

from __future__ import annotations

import numbers
from pathlib import Path
from typing import Any

import numpy as np

from robosmc.config import Scenario, load_scenario
from robosmc.control.laws import LAWS
from robosmc.robots.base import Array
from robosmc.robots.build import build_robots
from robosmc.robots.two_link import TwoLinkArm
from robosmc.sim.control_step import (
    CALL_NONFINITE,
    CALL_NOT_RESET,
    CALL_T_NONFINITE,
    N_SCALARS,
    S_COUNT,
    S_LAW,
    S_READY,
    ControlStep,
    StageSplit,
    state_size,
)

_F8 = np.dtype(np.float64)


def _law_of_tag(tag: float) -> str | None:
    """The name of the registered law whose state tag (``1.0 + id``) is ``tag``, or None."""
    return next((name for name, r in LAWS.items() if 1.0 + r.id == tag), None)


def _time(t: Any) -> float:
    """``t`` as a float; a bool, a string, None or a complex number is refused."""
    if type(t) is float:
        return t
    if isinstance(t, np.ndarray) and t.ndim == 0 and t.dtype.kind in "fiu":
        return float(t)
    if isinstance(t, bool | np.bool_) or not isinstance(t, numbers.Real):
        raise TypeError(f"t must be a real number [s], got {t!r}")
    return float(t)


class Controller:
    """The law of a scenario, stepped by an outside loop (docs/controller.md).

    Build it with :meth:`from_scenario`; then ``reset(t0, q, dq)`` once and
    ``tau = step(t, q, dq)`` at every control sample. The law, its gains, the nominal
    model, the reference, the control period ``control_every · dt``, the dq estimator and
    the torque limit are the scenario's; the sensor's and the plant's stages (noise,
    encoder, delays, motor lag, rate limit, friction, the disturbance, the true robot) are
    not the controller's and are left to the loop that steps it (:func:`split_stages`).

    Parameters
    ----------
    scenario : Scenario
        The run whose controller this is.
    nominal : robot, optional
        The controller's model in place of the scenario's nominal robot, of the scenario's
        size: a :class:`~robosmc.robots.two_link.TwoLinkArm` (compiled in), a
        :class:`~robosmc.robots.pinocchio_robot.PinocchioRobot` (``rnea``), or any object
        with ``n`` and ``inverse_dynamics_into(q, dq, ddq, out)``.

    Notes
    -----
    ``step`` never returns a torque that is not finite: finite measurements that overflow
    inside the law or the nominal model raise :class:`~robosmc.errors.NonFiniteTorque`
    and the sample is undone (docs/controller.md, "The guard").

    ``step`` allocates nothing for float64 vectors of size n (any strides) and returns the
    same read-only array every call: the torque of the latest step, overwritten by the
    next (copy it to keep it). The first :meth:`reset` compiles the kernel, or loads it
    from numba's on-disk cache, and runs it once on a scratch state; later calls only run
    it. (Pinocchio's ``rnea`` binding itself returns a new array per call, freed at once.)
    """

    def __init__(self, scenario: Scenario, *, nominal: Any = None) -> None:
        if not isinstance(scenario, Scenario):
            raise TypeError(f"scenario must be a robosmc.Scenario, got {type(scenario).__name__}")
        n = len(scenario.initial.q0)
        if nominal is None:
            nominal = build_robots(scenario.robot)[1]
        elif not isinstance(nominal, TwoLinkArm) and not (
            hasattr(nominal, "inverse_dynamics_into") and hasattr(nominal, "n")
        ):
            raise TypeError(
                "nominal must be a robot with n and inverse_dynamics_into, "
                f"got {type(nominal).__name__}"
            )
        if nominal.n != n:
            raise ValueError(f"nominal has n = {nominal.n} joints, the scenario has {n}")
        control = ControlStep(scenario, nominal)
        self._scenario = scenario
        self._n = n
        self._shape = (n,)
        # The buffers and the sample are the engine's (robosmc.sim.control_step); the
        # controller checks what it is handed and names what it refuses.
        self._control = control
        self._step = control.step
        self._tau = control.tau

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_scenario(cls, scenario: Scenario | str | Path, *, nominal: Any = None) -> Controller:
        """The controller of ``scenario`` (a :class:`~robosmc.config.Scenario` or a file).

        Parameters
        ----------
        scenario : Scenario, str or Path
            The scenario, or the path of a scenario file (:func:`robosmc.load_scenario`).
        nominal : robot, optional
            The controller's model in place of the scenario's nominal robot.

        Raises
        ------
        ConfigError
            For a scenario file that does not load, naming the field.

        Examples
        --------
        >>> import numpy as np, robosmc
        >>> ctrl = robosmc.Controller.from_scenario(robosmc.paper_scenario("stismc"))
        >>> q0, dq0 = np.array([1.0, 1.5]), np.zeros(2)
        >>> ctrl.reset(0.0, q0, dq0)
        >>> ctrl.step(0.0, q0, dq0).shape
        (2,)
        """
        if isinstance(scenario, str | Path):
            scenario = load_scenario(scenario)
        return cls(scenario, nominal=nominal)

    # ------------------------------------------------------------------ properties

    @property
    def n(self) -> int:
        """Degrees of freedom."""
        return self._n

    @property
    def law(self) -> str:
        """The law's name (``"stismc"``, …)."""
        return self._control.law.name

    @property
    def scenario(self) -> Scenario:
        """The scenario the controller was built from."""
        return self._scenario

    @property
    def nominal(self) -> Any:
        """The controller's model of the robot."""
        return self._control.nominal

    @property
    def stages(self) -> StageSplit:
        """The scenario's hardware stages, split at the controller (:func:`split_stages`)."""
        return self._control.split

    @property
    def control_period(self) -> float:
        """``control_every · dt`` [s]: the time the law's states advance per step."""
        return self._control.t_control

    @property
    def tau(self) -> Array:
        """The torque of the latest step [N m] (read-only view; zero after :meth:`reset`)."""
        return self._tau

    @property
    def w(self) -> Array:
        """The law's outer command of the latest step, acceleration units (read-only view)."""
        return self._control.w

    @property
    def q_ref(self) -> Array:
        """The reference at the latest step's time (read-only view)."""
        return self._control.q_ref

    @property
    def dq_ref(self) -> Array:
        """The reference's velocity at the latest step's time (read-only view)."""
        return self._control.dq_ref

    @property
    def ddq_ref(self) -> Array:
        """The reference's acceleration at the latest step's time (read-only view)."""
        return self._control.ddq_ref

    @property
    def q_measured(self) -> Array:
        """q as the law used it at the latest step (read-only view)."""
        return self._control.q_measured

    @property
    def dq_measured(self) -> Array:
        """dq as the law used it at the latest step, after the dq estimator (read-only)."""
        return self._control.dq_measured

    @property
    def s(self) -> Array | None:
        """The sliding variable of the latest step (read-only view), None for CTC."""
        return self._control.s

    @property
    def d_hat(self) -> Array | None:
        """The disturbance estimate of the latest step, acceleration units (read-only
        view), None for the laws without one (all but ST-ISMC)."""
        return self._control.d_hat

    @property
    def state(self) -> Array:
        """A snapshot of everything the controller carries (a copy; see :meth:`set_state`)."""
        return self._control.live.copy()

    def set_state(self, state: Array) -> None:
        """Restore a snapshot taken by :attr:`state` (of a controller of the same scenario).

        Restoring a snapshot and stepping on reproduces the continuation exactly. The
        snapshot is checked first, and nothing changes if it is refused.

        Raises
        ------
        ValueError
            Naming ``state``: not a float64 vector of this controller's snapshot size (one
            of a controller of another number of joints), an entry not finite, a snapshot
            of another law's controller, or one whose counters no controller writes.
        """
        state = np.asarray(state)
        size = self._control.size
        if state.dtype != _F8 or state.shape != (size,):
            sizes = {state_size(m): m for m in range(1, max(state.size, 1) + 1)}
            other = sizes.get(state.size, 0) if state.ndim == 1 else 0
            of = f" (a controller of n = {other})" if other else ""
            raise ValueError(
                f"state must be a float64 array of shape ({size},) (from Controller.state "
                f"of a controller of n = {self._n}), got {state.dtype} {state.shape}{of}"
            )
        bad = np.flatnonzero(~np.isfinite(state))
        if bad.size:
            raise ValueError(
                f"state must be finite, got {state[bad[0]]} at index {bad[0]} "
                f"({bad.size} of {size} entries not finite)"
            )
        scalars = state[size - N_SCALARS :]
        tag = float(scalars[S_LAW])
        if tag != self._control.tag:
            other = _law_of_tag(tag)
            got = f"one of a {other!r} controller" if other else f"law tag {tag!r}"
            raise ValueError(
                f"state must be a snapshot of a {self.law!r} controller (Controller.state), "
                f"got {got}"
            )
        ready, count = float(scalars[S_READY]), float(scalars[S_COUNT])
        if ready not in (0.0, 1.0) or count < 0.0 or not count.is_integer():
            raise ValueError(
                f"state must be a snapshot from Controller.state, got the counters "
                f"ready = {ready!r}, steps = {count!r}"
            )
        self._control.live[:] = state

    # ------------------------------------------------------------------ the loop

    def _vector(self, name: str, x: Any) -> Array:
        """``x`` as a float64 vector of size n (itself, where it is one: any strides).

        Real numbers only: a bool, complex, string or object entry is refused (numpy
        would read True as 1.0 and drop an imaginary part).
        """
        if type(x) is np.ndarray and x.dtype is _F8 and x.shape == self._shape:
            return x
        try:
            arr = np.asarray(x)
        except ValueError:  # a ragged list
            raise ValueError(f"{name} must be a vector of size {self._n}, got {x!r}") from None
        listed = isinstance(x, list | tuple) and arr.ndim == 1
        items = x if listed else arr.ravel() if arr.dtype == object else ()
        if (arr.dtype.kind not in "fiuO") or any(
            isinstance(v, bool | np.bool_) or not isinstance(v, numbers.Real) for v in items
        ):
            raise TypeError(f"{name} must hold real numbers, got {arr.dtype} {x!r}")
        if arr.shape != self._shape:
            raise ValueError(f"{name} must have size {self._n}, got shape {arr.shape}")
        return np.asarray(arr, dtype=float)

    def reset(self, t: float, q: Array, dq: Array) -> None:
        """Start over at time ``t`` [s], the robot at the measurement (q, dq).

        Every state (the law's, the dq estimator's) is cleared and the torque set to zero.
        The first :meth:`step` (at ``t`` or later) starts the law from its own measurement
        (``law_init``), as the loop's first sample does. The first reset compiles the
        kernel (or loads it from the cache) and runs it on a scratch state, so that no
        later call compiles anything.

        Raises
        ------
        TypeError
            Naming ``q``, ``dq`` or ``t``: not real numbers (a bool, a string, complex).
        ValueError
            Naming ``q``, ``dq`` or ``t``: a vector not of size n, or not finite.
        """
        t = _time(t)
        q = self._vector("q", q)
        dq = self._vector("dq", dq)
        control = self._control
        if not np.isfinite(t):
            raise control.refusal(CALL_T_NONFINITE, t, q, dq)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
            raise control.refusal(CALL_NONFINITE, t, q, dq)
        control.reset(t, q, dq)

    def step(self, t: float, q: Array, dq: Array) -> Array:
        """The torque [N m] to apply from time ``t`` [s] on, for the measurement (q, dq).

        One control sample: the dq estimator, the reference at ``t``, the law's step over
        the control period, the nominal inverse dynamics, the torque limit. ``t`` is taken
        as given (it need not lie on a grid): it sets the reference, while the law's
        states advance by :attr:`control_period` per step, so call it once per control
        period.

        Returns
        -------
        array (n,)
            The same read-only array at every call (:attr:`tau`), overwritten by the next.

        Raises
        ------
        TypeError
            Naming ``q``, ``dq`` or ``t``: not real numbers (a bool, a string, None,
            complex). Nothing changes then.
        ValueError
            Naming ``q``, ``dq`` or ``t``: a vector not of size n, a non-finite entry, a
            ``t`` before the previous step's (or equal to it). Nothing changes then.
        NonFiniteTorque
            For finite measurements whose torque (or any state of the law) would not be
            finite (``q = 1e200``: an overflow inside the law or the nominal model),
            naming the quantity and its value. The sample is undone: nothing changes, the
            torque stays the previous step's.
        RuntimeError
            A step before :meth:`reset`.
        """
        if type(t) is not float:
            t = _time(t)
        shape = self._shape
        if type(q) is not np.ndarray or q.dtype is not _F8 or q.shape != shape:
            q = self._vector("q", q)
        if type(dq) is not np.ndarray or dq.dtype is not _F8 or dq.shape != shape:
            dq = self._vector("dq", dq)
        control = self._control
        if not control.fast:
            if control.scalars[S_READY] == 0.0:
                raise control.refusal(CALL_NOT_RESET, t, q, dq)
            control.warm_up(t, q, dq)
        self._step(t, q, dq)
        return self._tau
