"""The whole closed loop (true plant, linearising feedback at p0, optional pre-filter) as one ODE.

This is the monolithic reference that design and co-simulation are checked against. The state
is z = [x (plant), zeta (feedback), xK (pre-filter)]. Signal flow (Fig. 1, docs/design.md):

    r, r', ...  = reference(t)
    y           = plant output (SCARA q; crane [xm, zm])
    wiring "error":    ybar_r = K (r - y),      feedback gets ybar_r only (eqs 8-11)
    wiring "additive": ybar_r = r + K (r - y),  feedback gets ybar_r and r's derivatives
    no pre-filter:     ybar_r = r,              feedback gets r and its derivatives
    u           = feedback(x, zeta, ybar_r and derivatives)

Examples
--------
>>> loop = scara_loop(reference=Step([1.0, 1.0, 0.1, 1.0]))
>>> res = loop.simulate(3.0, 0.5)
>>> res.t.tolist()
[0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from varload import machines
from varload.machines import SCARA_STEP  # re-exported here: the step amplitudes are declared in machines
from varload.plants import SingularityError, crane, scara
from varload.plants.crane import CraneParams
from varload.plants.scara import ScaraParams

from .crane import CraneFeedback
from .linear import LinearFilter
from .reference import Step, crane_sinusoid
from .scara import ScaraFeedback


@dataclass(frozen=True)
class Plant:
    """A plant as the loop needs it: x' = rhs(x, u), y = output(x), a default initial state."""

    name: str
    n_states: int
    rhs: Callable[[np.ndarray, np.ndarray], np.ndarray]
    output: Callable[[np.ndarray], np.ndarray]
    x0: np.ndarray
    output_names: tuple[str, ...]
    input_names: tuple[str, ...]


def scara_plant(p: ScaraParams, q0=None) -> Plant:
    x0 = np.zeros(scara.N_STATES)
    if q0 is not None:  # at rest at q0
        x0[:4] = q0
    return Plant(
        "scara",
        scara.N_STATES,
        lambda x, u: scara.rhs(x, u, p),
        lambda x: x[:4],
        x0,
        machines.MACHINES["scara"].outputs,
        tuple(f"tau[{i}]" for i in range(1, 5)),
    )


def crane_plant(p: CraneParams, xm0: float = 0.0, zm0: float = 2.0) -> Plant:
    return Plant(
        "crane",
        crane.N_STATES,
        lambda x, u: crane.rhs(x, u, p),
        lambda x: crane.load_position(x, p),
        crane.idle_state(xm0, zm0, p),
        machines.MACHINES["crane"].outputs,
        ("F", "T"),
    )


@dataclass(frozen=True)
class LoopResult:
    """Samples of a closed-loop run at the communication grid t = t0 + k dt."""

    t: np.ndarray
    x: np.ndarray  # (N, n_plant_states)
    zeta: np.ndarray  # (N, n_feedback_states)
    xK: np.ndarray  # (N, n_prefilter_states)
    r: np.ndarray  # (N, n_outputs): the reference
    ybar: np.ndarray  # (N, n_outputs): the modified reference seen by the feedback
    y: np.ndarray  # (N, n_outputs)
    u: np.ndarray  # (N, n_inputs)
    output_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()


@dataclass(frozen=True)
class ClosedLoop:
    """Plant with true parameters, feedback with nominal ones, optional pre-filter K(s)."""

    plant: Plant
    feedback: ScaraFeedback | CraneFeedback
    reference: object
    prefilter: LinearFilter | None = None
    wiring: str = "additive"
    n_outputs: int = field(init=False)

    def __post_init__(self):
        if self.wiring not in machines.WIRINGS:
            raise ValueError(f"wiring = {self.wiring!r}: expected one of {tuple(machines.WIRINGS)}")
        n = self.plant.output(self.plant.x0).size
        object.__setattr__(self, "n_outputs", n)
        if self.reference.n != n:
            raise ValueError(f"reference has {self.reference.n} channels, the plant {n} outputs")
        K = self.prefilter
        if K is not None and K.D.shape != (n, n):
            raise ValueError(f"pre-filter must be {n}x{n} (D is {K.D.shape})")

    @property
    def n_states(self) -> int:
        nK = 0 if self.prefilter is None else self.prefilter.n_states
        return self.plant.n_states + self.feedback.n_states + nK

    def split(self, z):
        n1 = self.plant.n_states
        n2 = n1 + self.feedback.n_states
        return z[:n1], z[n1:n2], z[n2:]

    def initial_state(self, x0=None, zeta0=None, xK0=None) -> np.ndarray:
        x0 = self.plant.x0 if x0 is None else np.asarray(x0, dtype=float)
        zeta0 = self.feedback.initial_state() if zeta0 is None else np.asarray(zeta0, dtype=float)
        if xK0 is None:
            xK0 = np.zeros(0) if self.prefilter is None else self.prefilter.x0
        return np.concatenate([x0, zeta0, np.asarray(xK0, dtype=float)])

    def controller_inputs(self, t_ref: float, z):
        """(r, y, e, fb_ref): reference, output, pre-filter input r - y and the reference rows
        the feedback sees (ybar_r and, unless the wiring is "error", r's derivatives)."""
        x, _, xK = self.split(z)
        ref = self.reference.evaluate(t_ref, self.feedback.n_ref_derivatives)
        y = self.plant.output(x)
        fb_ref = ref.copy()
        e = ref[0] - y
        if self.prefilter is not None:
            k = self.prefilter.output(xK, e)
            if self.wiring == "error":
                fb_ref[:] = 0.0
                fb_ref[0] = k
            else:
                fb_ref[0] = ref[0] + k
        return ref[0], y, e, fb_ref

    def signals(self, t_ref: float, z):
        """(r, ybar, y, u, zeta_dot, xK_dot) at state z, with the reference taken at t_ref."""
        x, zeta, xK = self.split(z)
        r, y, e, fb_ref = self.controller_inputs(t_ref, z)
        xK_dot = np.zeros(0) if self.prefilter is None else self.prefilter.derivative(xK, e)
        u, zeta_dot = self.feedback.control(x, zeta, fb_ref)
        return r, fb_ref[0], y, u, zeta_dot, xK_dot

    def derivative(self, t_ref: float, z) -> np.ndarray:
        x = self.split(z)[0]
        *_, u, zeta_dot, xK_dot = self.signals(t_ref, z)
        return np.concatenate([self.plant.rhs(x, u), zeta_dot, xK_dot])

    def simulate_sampled(
        self, t_final: float, h: float, z0=None, *, t0: float = 0.0, rtol: float = 1e-11, atol: float = 1e-12
    ) -> LoopResult:
        """The loop as a co-simulation master runs it: sample-and-hold at the step h.

        At t_k = t0 + k h the controller inputs are sampled from the state; over [t_k, t_k + h]
        the plant sees u_k held, the feedback's zeta integrates with (x_k, reference_k) held and
        the pre-filter's state with e_k held -- what each FMU does with its inputs held. Each
        interval is solved by solve_ivp (not the FMUs' RK4), so this is an independent check of
        the packaging.
        """
        n = _step_count(t0, t_final, h)
        times = t0 + h * np.arange(n + 1)
        z = self.initial_state() if z0 is None else np.asarray(z0, dtype=float)
        Z = [z]
        for k in range(n):
            x_k, zeta_k, xK_k = self.split(z)
            _, _, e_k, fb_ref = self.controller_inputs(times[k], z)
            u_k, _ = self.feedback.control(x_k, zeta_k, fb_ref)
            K = self.prefilter
            zeta_rate = self.feedback.zeta_rate

            def f(t, zz):
                x, zeta, xK = self.split(zz)
                parts = [self.plant.rhs(x, u_k), zeta_rate(x_k, zeta, fb_ref)]
                if K is not None:
                    parts.append(K.derivative(xK, e_k))
                return np.concatenate(parts)

            try:
                sol = solve_ivp(f, (times[k], times[k + 1]), z, method="DOP853", rtol=rtol, atol=atol)
            except SingularityError as err:
                raise SingularityError(f"t = {times[k]:.9g} s: {err}") from err
            if not sol.success:
                raise RuntimeError(f"sampled loop integration failed after t = {times[k]}: {sol.message}")
            z = sol.y[:, -1]
            Z.append(z)
        return self._sample(times, np.array(Z))

    def simulate(
        self,
        t_final: float,
        dt: float,
        z0=None,
        *,
        t0: float = 0.0,
        rtol: float = 1e-10,
        atol: float = 1e-10,
        method: str = "DOP853",
    ) -> LoopResult:
        """Integrate from t0 to t_final, sampling at t0 + k dt (k integer, no drift).

        The integration stops at every reference breakpoint (e.g. the step time) so that no
        step straddles a jump; inside [a, b) the reference is taken just before b.
        A SingularityError is re-raised with the time at which it happened.
        """
        n_steps = _step_count(t0, t_final, dt)
        times = t0 + dt * np.arange(n_steps + 1)
        z = self.initial_state() if z0 is None else np.asarray(z0, dtype=float)
        edges = [t0] + [b for b in sorted(self.reference.breakpoints) if t0 < b < t_final] + [t_final]
        states = []
        for a, b in zip(edges[:-1], edges[1:]):
            last = b == t_final
            t_eval = times[(times >= a) & ((times <= b) if last else (times < b))]
            if t_eval.size == 0 or t_eval[-1] != b:
                t_eval = np.append(t_eval, b)
            b_left = np.nextafter(b, -np.inf)

            def f(t, zz, b_left=b_left):
                try:
                    return self.derivative(min(t, b_left), zz)
                except SingularityError as err:
                    raise SingularityError(f"t = {t:.9g} s: {err}") from err

            sol = solve_ivp(f, (a, b), z, method=method, t_eval=t_eval, rtol=rtol, atol=atol)
            if not sol.success:
                raise RuntimeError(f"closed loop integration failed on [{a}, {b}]: {sol.message}")
            z = sol.y[:, -1]
            keep = sol.y if last else sol.y[:, sol.t < b]
            states.append(keep.T)
        Z = np.vstack(states)
        return self._sample(times, Z)

    def _sample(self, times, Z) -> LoopResult:
        rows = [self.signals(t, z)[:4] for t, z in zip(times, Z)]
        r, ybar, y, u = (np.array([row[i] for row in rows]) for i in range(4))
        n1 = self.plant.n_states
        n2 = n1 + self.feedback.n_states
        return LoopResult(
            times, Z[:, :n1], Z[:, n1:n2], Z[:, n2:], r, ybar, y, u, self.plant.output_names, self.plant.input_names
        )


def _step_count(t0: float, t_final: float, dt: float) -> int:
    n = int(round((t_final - t0) / dt))
    if n < 1 or abs(t0 + n * dt - t_final) > 1e-9 * max(1.0, abs(t_final)):
        raise ValueError(f"(t_final - t0) = {t_final - t0} is not a positive multiple of dt = {dt}")
    return n


def scara_loop(
    p: ScaraParams | None = None,
    p0: ScaraParams | None = None,
    *,
    reference=None,
    prefilter: LinearFilter | None = None,
    wiring: str = "additive",
    feedback: ScaraFeedback | None = None,
    y0=None,
) -> ClosedLoop:
    """SCARA closed loop; defaults: nominal plant and feedback, steps SCARA_STEP at t = 1 s, at
    rest at q = 0 (``y0``: at rest there)."""
    p = ScaraParams() if p is None else p
    feedback = ScaraFeedback(p0 if p0 is not None else ScaraParams()) if feedback is None else feedback
    reference = Step(SCARA_STEP, t_step=1.0) if reference is None else reference
    return ClosedLoop(scara_plant(p, y0), feedback, reference, prefilter, wiring)


def crane_loop(
    p: CraneParams | None = None,
    p0: CraneParams | None = None,
    *,
    reference=None,
    prefilter: LinearFilter | None = None,
    wiring: str = "additive",
    feedback: CraneFeedback | None = None,
    xm0: float = 0.0,
    zm0: float = 2.0,
    y0=None,
) -> ClosedLoop:
    """Crane closed loop; defaults: nominal plant and feedback, the sinusoid of eq 36, idle at (0, 2)
    (``y0``: idle at (xm0, zm0) = y0)."""
    xm0, zm0 = (xm0, zm0) if y0 is None else (float(y0[0]), float(y0[1]))
    p = CraneParams() if p is None else p
    feedback = CraneFeedback(p0 if p0 is not None else CraneParams()) if feedback is None else feedback
    reference = crane_sinusoid() if reference is None else reference
    return ClosedLoop(crane_plant(p, xm0, zm0), feedback, reference, prefilter, wiring)
