"""The control law of a scenario as an object that someone else's loop steps.

:class:`Controller` runs the control sample of the sampled-data loop (docs/model.md §3, §4,
§7) on measurements handed to it, at the times handed to it: a real robot's fixed-rate
loop, a MuJoCo plant, a test harness. It types none of the maths again: one small kernel,
:func:`controller_sample`, calls the very functions :func:`robosmc.sim.loop.advance` calls
at a control sample — the dq estimator (:func:`robosmc.sim.stages.measure`), the reference
(:func:`~robosmc.references.reference_into`), the law's part of the sample
(:func:`~robosmc.control.laws.law_sample`: the errors, ``law_init`` / ``law_step``, the
acceleration command), the nominal inverse dynamics of the analytic arm
(:func:`~robosmc.robots.dispatch.robot_inverse_dynamics`), the torque limit
(:func:`robosmc.sim.stages.actuate`) — and the loop's state check
(:func:`~robosmc.sim.loop.check_state`). Any other nominal robot's inverse dynamics runs
between that kernel and a second one that applies the torque limit
(:func:`controller_torque`): ``pinocchio.rnea`` into the nominal model's own data, as in
the door loop of :mod:`robosmc.sim.doors`, or the robot's ``inverse_dynamics_into``.

Which stages are the controller's (:func:`split_stages`, docs/controller.md):

* the controller's: the reference, the law and its states, the nominal model, the control
  period (the law's integrators advance by ``control_every · dt`` per step), the dq
  estimator (``sensing.dq_estimator``) and the torque limit (``sim.tau_max``);
* the sensor's: measurement noise (``[noise]``), encoder quantization
  (``sensing.encoder_counts``), measurement delay (``sensing.delay``);
* the plant's: the true robot, the external torque (``[disturbance]``), friction
  (``[friction]``), and the actuator: transport delay, motor lag (``actuation.motor_tc``,
  formerly ``sim.tau_filter_tc``), rate limit.

Stepped against the project's own plant (RK4 under the zero-order hold on the scenario's
grid, the sensor's and the actuator's stages of :func:`split_stages` around it), the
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

from robosmc._jit import kernel_codegen
from robosmc.config import Scenario, load_scenario
from robosmc.control.laws import LAWS, law
from robosmc.errors import NonFiniteTorque
from robosmc.rng import RNG_STATE_SIZE
from robosmc.robots.base import Array
from robosmc.robots.build import build_robots
from robosmc.robots.two_link import TwoLinkArm
from robosmc.sim.control_step import (
    C_DDQ_CMD,
    C_DDQ_REF,
    C_DQ_REF,
    C_DQM,
    C_Q_REF,
    C_QM,
    C_TAU,
    C_TAU_CMD,
    C_W,
    CALL_NONFINITE,
    CALL_NOT_RESET,
    CALL_OK,
    CALL_OUTPUT_NONFINITE,
    CALL_T_NONFINITE,
    CALL_T_NOT_AFTER,
    K_T_CONTROL,
    MODE_GUARD,
    MODE_LAW,
    MODE_STEP,
    N_SCALARS,
    S_COUNT,
    S_LAW,
    S_READY,
    S_T,
    StageSplit,
    controller_sample_law,
    controller_torque_jit,
    entry_point,
    pack_constants,
    split_stages,
    state_size,
    state_views,
    swap_back,
)
from robosmc.sim.kernel_io import pack

_F8 = np.dtype(np.float64)
_GUARDED_STEP = MODE_STEP | MODE_GUARD
_GUARDED_LAW = MODE_LAW | MODE_GUARD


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


def _values(x: Any) -> list[float]:
    return [float(v) for v in np.ravel(x)]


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
        elif not (hasattr(nominal, "inverse_dynamics_into") and hasattr(nominal, "n")):
            raise TypeError(
                "nominal must be a robot with n and inverse_dynamics_into, "
                f"got {type(nominal).__name__}"
            )
        if nominal.n != n:
            raise ValueError(f"nominal has n = {nominal.n} joints, the scenario has {n}")
        inp = pack(scenario, robots=(nominal, nominal))
        split = split_stages(inp)
        self._scenario = scenario
        self._law = law(scenario.controller.name)
        self._n = n
        self._shape = (n,)
        self._nominal = nominal
        self._split = split
        # One buffer holds every piece of state, so that a snapshot is one copy; the
        # kernel keeps the state a step starts from after it (MODE_GUARD).
        self._size = state_size(n)
        self._buffer = np.zeros(2 * self._size)
        self._live = self._buffer[: self._size]
        self._tag = 1.0 + self._law.id
        self._z, self._aux, rows, _, _, self._scalars = state_views(self._buffer, n)
        self._scalars[S_LAW] = self._tag
        self._rows = rows
        view = self._read_only
        self._tau = view(rows[C_TAU])
        self._w = view(rows[C_W])
        self._q_ref, self._dq_ref = view(rows[C_Q_REF]), view(rows[C_DQ_REF])
        self._ddq_ref = view(rows[C_DDQ_REF])
        self._qm, self._dqm = view(rows[C_QM]), view(rows[C_DQM])
        self._s = view(self._aux[:, 0]) if self._law.has_sliding_variable else None
        self._d_hat = view(self._aux[:, 1]) if self._law.has_estimate else None
        # The inverse dynamics: compiled in (the analytic arm), or between the two kernels.
        self._inverse: Any = None
        self._rnea: Any = None
        tau_nom = rows[C_TAU_CMD]
        if hasattr(nominal, "dynamics_views"):
            import pinocchio as pin

            model, data, tau_nom, _ = nominal.dynamics_views()
            self._rnea = (pin.rnea, model, data)
        elif not isinstance(nominal, TwoLinkArm):
            self._inverse = nominal.inverse_dynamics_into
        self._compiled_in = self._rnea is None and self._inverse is None
        consts, _, n_gains, n_terms = pack_constants(inp)
        self._ddq_cmd = rows[C_DDQ_CMD]
        self._tau_nom = tau_nom
        self._fixed = (
            inp.law,
            int(inp.signals.ref_kind),
            n_gains,
            n_terms,
            consts,
            self._buffer,
            np.zeros(RNG_STATE_SIZE, dtype=np.int64),
        )
        self._torque_args = (tau_nom, consts, self._buffer, n_gains, n_terms)
        t_control = float(consts[K_T_CONTROL])
        self._t_control = t_control
        self._kernel: Any = controller_sample_law
        self._torque: Any = controller_torque_jit
        self._fast = False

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

    @staticmethod
    def _read_only(view: Array) -> Array:
        out = view.view()
        out.flags.writeable = False
        return out

    # ------------------------------------------------------------------ properties

    @property
    def n(self) -> int:
        """Degrees of freedom."""
        return self._n

    @property
    def law(self) -> str:
        """The law's name (``"stismc"``, …)."""
        return self._law.name

    @property
    def scenario(self) -> Scenario:
        """The scenario the controller was built from."""
        return self._scenario

    @property
    def nominal(self) -> Any:
        """The controller's model of the robot."""
        return self._nominal

    @property
    def stages(self) -> StageSplit:
        """The scenario's hardware stages, split at the controller (:func:`split_stages`)."""
        return self._split

    @property
    def control_period(self) -> float:
        """``control_every · dt`` [s]: the time the law's states advance per step."""
        return self._t_control

    @property
    def tau(self) -> Array:
        """The torque of the latest step [N m] (read-only view; zero after :meth:`reset`)."""
        return self._tau

    @property
    def w(self) -> Array:
        """The law's outer command of the latest step, acceleration units (read-only view)."""
        return self._w

    @property
    def q_ref(self) -> Array:
        """The reference at the latest step's time (read-only view)."""
        return self._q_ref

    @property
    def dq_ref(self) -> Array:
        """The reference's velocity at the latest step's time (read-only view)."""
        return self._dq_ref

    @property
    def ddq_ref(self) -> Array:
        """The reference's acceleration at the latest step's time (read-only view)."""
        return self._ddq_ref

    @property
    def q_measured(self) -> Array:
        """q as the law used it at the latest step (read-only view)."""
        return self._qm

    @property
    def dq_measured(self) -> Array:
        """dq as the law used it at the latest step, after the dq estimator (read-only)."""
        return self._dqm

    @property
    def s(self) -> Array | None:
        """The sliding variable of the latest step (read-only view), None for CTC."""
        return self._s

    @property
    def d_hat(self) -> Array | None:
        """The disturbance estimate of the latest step, acceleration units (read-only
        view), None for the laws without one (all but ST-ISMC)."""
        return self._d_hat

    @property
    def state(self) -> Array:
        """A snapshot of everything the controller carries (a copy; see :meth:`set_state`)."""
        return self._live.copy()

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
        size = self._size
        if state.dtype != _F8 or state.shape != (size,):
            per_joint = state_size(2) - state_size(1)
            other = (state.size - N_SCALARS) / per_joint if state.ndim == 1 else 0
            of = f" (a controller of n = {other:.0f})" if other >= 1 and other.is_integer() else ""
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
        if tag != self._tag:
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
        self._live[:] = state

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

    def _refuse(self, code: int, t: float, q: Array, dq: Array) -> None:
        if code == CALL_NONFINITE:
            name, x = ("q", q) if not np.all(np.isfinite(q)) else ("dq", dq)
            raise ValueError(f"{name} must be finite, got {_values(x)}")
        if code == CALL_T_NOT_AFTER:
            last = self._scalars[S_T]
            raise ValueError(f"t must increase from one step to the next: got {t} after {last}")
        if code == CALL_T_NONFINITE:
            raise ValueError(f"t must be finite, got {t}")
        if code == CALL_OUTPUT_NONFINITE:
            raise self._overflow(t, q, dq)
        raise RuntimeError("step before reset: call reset(t, q, dq) first")

    def _overflow(self, t: float, q: Array, dq: Array) -> NonFiniteTorque:
        """The error of a refused sample, from what it made of the state (kept by the
        kernel after the state it restored)."""
        z, aux, rows, _, _, _ = state_views(self._buffer[self._size :], self._n)
        candidates = [("tau", rows[C_TAU]), ("tau_cmd", rows[C_TAU_CMD])]
        candidates += [("ddq_cmd", rows[C_DDQ_CMD]), ("w", rows[C_W])]
        candidates += [("s", aux[:, 0]), ("d_hat", aux[:, 1]), ("the law's state", z)]
        candidates += [("dq_measured", rows[C_DQM]), ("the state", self._buffer[self._size :])]
        name, value = next(c for c in candidates if not np.all(np.isfinite(c[1])))
        return NonFiniteTorque(t, q.copy(), dq.copy(), name, value.copy())

    def _clear(self, t: float) -> None:
        """Every state zero, ready to start at ``t``."""
        self._live[:] = 0.0
        self._scalars[S_LAW] = self._tag
        self._scalars[S_READY] = 1.0
        self._scalars[S_T] = t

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
        if not np.isfinite(t):
            raise ValueError(f"t must be finite, got {t}")
        for name, x in (("q", q), ("dq", dq)):
            if not np.all(np.isfinite(x)):
                raise ValueError(f"{name} must be finite, got {_values(x)}")
        if not self._fast:
            self._warm_up(t, q, dq)
        self._clear(t)

    def _warm_up(self, t: float, q: Array, dq: Array) -> None:
        """Compile (or load) the kernel and run a step and a refusal on a scratch state.

        The kernel is compiled for vectors of any strides, so that ``step`` can hand it
        any float64 vector of size n as it is.
        """
        saved = self._buffer.copy()
        strided = np.zeros((2, self._n, 2))[:, :, 0]  # the kernel's most general layout
        strided[0], strided[1] = q, dq
        args = (MODE_LAW, t, strided[0], strided[1], *self._fixed)
        try:
            with kernel_codegen():
                controller_sample_law(*args)
                if not self._compiled_in:
                    controller_torque_jit(*self._torque_args)
            self._kernel = entry_point(controller_sample_law, args)
            if not self._compiled_in:
                self._torque = entry_point(controller_torque_jit, self._torque_args)
            self._fast = True
            self._clear(t)
            try:
                self.step(t, strided[0], strided[1])
            except NonFiniteTorque:  # a measurement that overflows: refused at the real step
                pass
        finally:
            self._buffer[:] = saved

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
        if not self._fast:
            if self._scalars[S_READY] == 0.0:
                self._refuse(CALL_NOT_RESET, t, q, dq)
            self._warm_up(t, q, dq)
        kernel = self._kernel
        if self._compiled_in:
            code = kernel(_GUARDED_STEP, t, q, dq, *self._fixed)
        else:
            code = kernel(_GUARDED_LAW, t, q, dq, *self._fixed)
            if code == CALL_OK:
                try:
                    if self._rnea is not None:
                        rnea, model, data = self._rnea
                        rnea(model, data, self._qm, self._dqm, self._ddq_cmd)
                    else:
                        self._inverse(self._qm, self._dqm, self._ddq_cmd, self._tau_nom)
                except BaseException:  # the nominal model raised: undo the sample
                    swap_back(self._buffer, self._size)
                    raise
                code = self._torque(*self._torque_args)
        if code != CALL_OK:
            self._refuse(code, t, q, dq)
        return self._tau
