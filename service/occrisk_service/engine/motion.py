"""Discrete-time motion models with analytic Jacobians.

Every model maps a batch of states, controls and parameters one time step ahead,

    x_{t+1} = f(x_t, u_t, theta),

and returns the Jacobians A = df/dx, B = df/du and P = df/dtheta at the same
points. Arrays are batch-first: states (N, n), controls (N, m), parameters
(N, p); Jacobians (N, n, n), (N, n, m), (N, n, p).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .errors import InvalidInputError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Jacobians:
    """Jacobians of one step: ``state`` (N, n, n), ``control`` (N, n, m), ``parameters``
    (N, n, p)."""

    state: FloatArray
    control: FloatArray
    parameters: FloatArray


@dataclass(frozen=True, eq=False)
class MotionModel:
    """Base class: names and nominal values, plus ``step`` and ``jacobians``.

    Models with parameters have one dataclass field per parameter name holding its
    nominal value, so ``cls(dt=..., **nominal)`` builds any model.

    Attributes
    ----------
    name : str
        Wire name of the model (``"unicycle"``, ...).
    state_names, control_names, parameter_names : tuple of str
        Meaning of each component, in order.
    nominal_parameters : array (p,)
        Parameter values used when a parameter is not declared uncertain.
    dt : float
        Time step (s).
    heading_index : int or None
        Index of the heading (rad) in the state, if the model has one. The planar
        position is always state components 0 and 1.
    linear : bool
        True when f is affine in (x, u), so analytic propagation is exact.
    elementwise : bool
        True when :meth:`step` and :meth:`jacobians` compute each output row from the
        same input row by elementwise operations only (no matrix products), so a row's
        result does not depend on how many rows are evaluated at once: a batch may step
        all its candidates in one call and still match each candidate's single run bit
        for bit. False (the safe default) steps candidates one at a time.
    """

    dt: float
    name: str = field(init=False, default="")
    state_names: tuple[str, ...] = field(init=False, default=())
    control_names: tuple[str, ...] = field(init=False, default=())
    parameter_names: tuple[str, ...] = field(init=False, default=())
    heading_index: int | None = field(init=False, default=None)
    linear: bool = field(init=False, default=False)
    elementwise: bool = field(init=False, default=False)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise InvalidInputError("dt must be a finite number > 0 (s)", ("dt",))

    @property
    def n_state(self) -> int:
        return len(self.state_names)

    @property
    def n_control(self) -> int:
        return len(self.control_names)

    @property
    def nominal_parameters(self) -> FloatArray:
        return np.zeros(0)

    def step(self, state: FloatArray, control: FloatArray, parameters: FloatArray) -> FloatArray:
        """Advance a batch of states by one time step, ``x' = f(x, u, theta)``.

        Parameters
        ----------
        state : ndarray, shape (N, n)
            States x_t (units of :attr:`state_names`; headings in rad).
        control : ndarray, shape (N, m)
            Controls u_t.
        parameters : ndarray, shape (N, p)
            Model parameters theta, one row per state.

        Returns
        -------
        ndarray, shape (N, n)
            States x_{t+1}.
        """
        raise NotImplementedError

    def step_rows(
        self, state: FloatArray, control: FloatArray, parameters: FloatArray, out: FloatArray
    ) -> None:
        """:meth:`step` in the component-major layout, written into ``out``.

        The Monte Carlo keeps its states component-major (one contiguous row of samples
        per state component), so a model that implements this steps them without
        gathering columns into rows and back (:attr:`has_step_rows`). Each output
        element is computed by the same floating-point operations, in the same order,
        as by :meth:`step`: the results are identical bit for bit.

        Parameters
        ----------
        state : ndarray, shape (n, ...)
            ``state[i]`` is component i of every state (units of :attr:`state_names`).
        control : ndarray, shape (m, ...)
            Controls, broadcastable against ``state[0]``.
        parameters : ndarray, shape (p, ...)
            Parameters, broadcastable against ``state[0]``.
        out : ndarray, shape (n, ...)
            Receives the next states; must not overlap ``state``.
        """
        raise NotImplementedError

    @property
    def has_step_rows(self) -> bool:
        """Whether the model implements :meth:`step_rows` (elementwise models only)."""
        return type(self).step_rows is not MotionModel.step_rows

    def jacobians(
        self, state: FloatArray, control: FloatArray, parameters: FloatArray
    ) -> Jacobians:
        """Jacobians of :meth:`step` at a batch of points.

        Parameters
        ----------
        state : ndarray, shape (N, n)
            States x_t.
        control : ndarray, shape (N, m)
            Controls u_t.
        parameters : ndarray, shape (N, p)
            Model parameters theta.

        Returns
        -------
        Jacobians
            ``state`` A = df/dx (N, n, n), ``control`` B = df/du (N, n, m) and
            ``parameters`` P = df/dtheta (N, n, p), at each point.
        """
        raise NotImplementedError


@dataclass(frozen=True, eq=False)
class Unicycle(MotionModel):
    """The lesson's unicycle (section 7) with velocity and yaw-rate scale factors.

    x' = x + s_v v cos(phi) dt,  y' = y + s_v v sin(phi) dt,  phi' = phi + s_w omega dt,
    with parameters (s_v, s_w) = (velocity_scale, yaw_rate_scale), nominally 1.
    """

    velocity_scale: float = 1.0
    yaw_rate_scale: float = 1.0
    name = "unicycle"
    state_names = ("x", "y", "heading")
    control_names = ("v", "omega")
    parameter_names = ("velocity_scale", "yaw_rate_scale")
    heading_index = 2
    elementwise = True

    def __post_init__(self) -> None:
        super().__post_init__()
        for param in ("velocity_scale", "yaw_rate_scale"):
            if not np.isfinite(getattr(self, param)):
                raise InvalidInputError(f"{param} must be finite", (param,))

    @property
    def nominal_parameters(self) -> FloatArray:
        return np.array([self.velocity_scale, self.yaw_rate_scale])

    def step(self, state: FloatArray, control: FloatArray, parameters: FloatArray) -> FloatArray:
        phi = state[:, 2]
        speed = parameters[:, 0] * control[:, 0] * self.dt
        return np.column_stack(
            [
                state[:, 0] + speed * np.cos(phi),
                state[:, 1] + speed * np.sin(phi),
                phi + parameters[:, 1] * control[:, 1] * self.dt,
            ]
        )

    def step_rows(
        self, state: FloatArray, control: FloatArray, parameters: FloatArray, out: FloatArray
    ) -> None:
        # The operations of step, in its order: x + ((s_v v) dt) cos(phi), ...
        phi = state[2]
        speed = parameters[0] * control[0]
        speed *= self.dt
        trig = np.cos(phi)
        trig *= speed
        np.add(state[0], trig, out=out[0])
        np.sin(phi, out=trig)
        trig *= speed
        np.add(state[1], trig, out=out[1])
        turn = np.multiply(parameters[1], control[1], out=speed)
        turn *= self.dt
        np.add(phi, turn, out=out[2])

    def jacobians(
        self, state: FloatArray, control: FloatArray, parameters: FloatArray
    ) -> Jacobians:
        n = state.shape[0]
        c, s = np.cos(state[:, 2]), np.sin(state[:, 2])
        v, omega = control[:, 0], control[:, 1]
        sv, sw = parameters[:, 0], parameters[:, 1]
        dt = self.dt
        a = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        a[:, 0, 2] = -sv * v * s * dt
        a[:, 1, 2] = sv * v * c * dt
        b = np.zeros((n, 3, 2))
        b[:, 0, 0] = sv * c * dt
        b[:, 1, 0] = sv * s * dt
        b[:, 2, 1] = sw * dt
        p = np.zeros((n, 3, 2))
        p[:, 0, 0] = v * c * dt
        p[:, 1, 0] = v * s * dt
        p[:, 2, 1] = omega * dt
        return Jacobians(a, b, p)


@dataclass(frozen=True, eq=False)
class Bicycle(MotionModel):
    """Kinematic bicycle about the rear axle.

    x' = x + v cos(phi) dt,  y' = y + v sin(phi) dt,  phi' = phi + v tan(delta) / L dt,
    with control (v, steering delta) and parameter L = wheelbase (m).
    """

    wheelbase: float = 1.0
    name = "bicycle"
    state_names = ("x", "y", "heading")
    control_names = ("v", "steering")
    parameter_names = ("wheelbase",)
    heading_index = 2
    elementwise = True

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (np.isfinite(self.wheelbase) and self.wheelbase > 0):
            raise InvalidInputError("wheelbase must be a finite number > 0 (m)", ("wheelbase",))

    @property
    def nominal_parameters(self) -> FloatArray:
        return np.array([self.wheelbase])

    def step(self, state: FloatArray, control: FloatArray, parameters: FloatArray) -> FloatArray:
        phi = state[:, 2]
        v = control[:, 0]
        dt = self.dt
        return np.column_stack(
            [
                state[:, 0] + v * np.cos(phi) * dt,
                state[:, 1] + v * np.sin(phi) * dt,
                phi + v * np.tan(control[:, 1]) / parameters[:, 0] * dt,
            ]
        )

    def step_rows(
        self, state: FloatArray, control: FloatArray, parameters: FloatArray, out: FloatArray
    ) -> None:
        # The operations of step, in its order: x + (v cos(phi)) dt, ...
        phi, v, dt = state[2], control[0], self.dt
        trig = np.cos(phi)
        trig *= v
        trig *= dt
        np.add(state[0], trig, out=out[0])
        np.sin(phi, out=trig)
        trig *= v
        trig *= dt
        np.add(state[1], trig, out=out[1])
        # New arrays, not in place: the operands may broadcast to a larger shape.
        turn = np.tan(control[1]) * v
        turn = turn / parameters[0]
        turn *= dt
        np.add(phi, turn, out=out[2])

    def jacobians(
        self, state: FloatArray, control: FloatArray, parameters: FloatArray
    ) -> Jacobians:
        n = state.shape[0]
        c, s = np.cos(state[:, 2]), np.sin(state[:, 2])
        v, delta = control[:, 0], control[:, 1]
        wheelbase = parameters[:, 0]
        dt = self.dt
        a = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        a[:, 0, 2] = -v * s * dt
        a[:, 1, 2] = v * c * dt
        b = np.zeros((n, 3, 2))
        b[:, 0, 0] = c * dt
        b[:, 1, 0] = s * dt
        b[:, 2, 0] = np.tan(delta) / wheelbase * dt
        b[:, 2, 1] = v / (wheelbase * np.cos(delta) ** 2) * dt
        p = np.zeros((n, 3, 1))
        p[:, 2, 0] = -v * np.tan(delta) / wheelbase**2 * dt
        return Jacobians(a, b, p)


@dataclass(frozen=True, eq=False)
class LinearModel(MotionModel):
    """Linear time-invariant model x' = A x + B u (``dt`` only labels the time axis).

    The planar position is state components 0 and 1; there is no heading.
    """

    a: FloatArray = field(default_factory=lambda: np.eye(2))
    b: FloatArray = field(default_factory=lambda: np.eye(2))
    name = "linear"
    linear = True

    def __post_init__(self) -> None:
        super().__post_init__()
        a = np.asarray(self.a, dtype=float)
        b = np.asarray(self.b, dtype=float)
        if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] < 2:
            raise InvalidInputError("A must be square with shape (n, n), n >= 2", ("A",))
        if b.ndim != 2 or b.shape[0] != a.shape[0] or b.shape[1] < 1:
            raise InvalidInputError(f"B must have shape ({a.shape[0]}, m), m >= 1", ("B",))
        for label, matrix in (("A", a), ("B", b)):
            if not np.all(np.isfinite(matrix)):
                raise InvalidInputError(f"{label} must contain only finite numbers", (label,))
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "state_names", tuple(f"x{i}" for i in range(a.shape[0])))
        object.__setattr__(self, "control_names", tuple(f"u{i}" for i in range(b.shape[1])))

    def step(self, state: FloatArray, control: FloatArray, parameters: FloatArray) -> FloatArray:
        return state @ self.a.T + control @ self.b.T

    def jacobians(
        self, state: FloatArray, control: FloatArray, parameters: FloatArray
    ) -> Jacobians:
        n = state.shape[0]
        return Jacobians(
            np.broadcast_to(self.a, (n, *self.a.shape)),
            np.broadcast_to(self.b, (n, *self.b.shape)),
            np.zeros((n, self.a.shape[0], 0)),
        )


@dataclass(frozen=True, eq=False)
class PointModel(LinearModel):
    """Holonomic point: x' = x + vx dt, y' = y + vy dt."""

    name = "point"

    def __post_init__(self) -> None:
        object.__setattr__(self, "a", np.eye(2))
        object.__setattr__(self, "b", self.dt * np.eye(2))
        super().__post_init__()
        object.__setattr__(self, "state_names", ("x", "y"))
        object.__setattr__(self, "control_names", ("vx", "vy"))


MOTION_MODELS: dict[str, type[MotionModel]] = {
    cls.name: cls for cls in (Unicycle, Bicycle, PointModel, LinearModel)
}
