"""Whole-plan refinement: minimise J over a feasible plan's entire control sequence.

Any planner's feasible plan (controls u_0..u_{K-1} at t_s, from the scenario's start) is polished by
projected L-BFGS (:mod:`planner.methods.lbfgs`) on

    F(u, s) = J(u, s) + w_zone sum_n max(R + m_zone - d(q_n), 0)^2          (soft-obstacle zones)
                      + w_zone sum_n max(m_zone - b(q_n), 0)^2              (workspace border, less its
                                                                             margin World.border_margin)
                      + w_goal max(|p_K - p_goal| - (r_goal - m_goal), 0)^2 (end inside the goal disk)

Variables: the controls (in the heading basis below), and one shared duration scale s: every
control period lasts s t_s instead of t_s, so at the fixed speed the plan can get shorter (or longer) by
a continuous amount. J is the objective's own rule (the exact arc rollout, composite Simpson's rule with
the objective's substeps S on every period, the running cost alpha + C_map + w_Phi Phi); at s = 1 and zero
penalty weights F equals :meth:`~planner.model.objective.Objective.plan_metrics`' J to round-off. q_n are the
Simpson nodes, d the signed distance to the nearest obstacle, b the distance to the border of the free
extent (the workspace less its margin, :attr:`~planner.model.world.World.free_extent`).

Gradient: exact, by reverse-mode differentiation through the exact arc rollout, written in complex
numbers. With a_k = u_k s t_s and L = v s t_s, the node at fraction f of period k is
q = P_k + L f e^{i theta_k} E(i a_k f), E(z) = (e^z - 1) / z, theta_k = theta_0 + sum_{j<k} a_j and
P_{k+1} = P_k + (node at f = 1); adjoints flow back with suffix sums, vectorised over all nodes (no loop
per node or period). The cost-map gradient is the bilinear map's analytic gradient (``surface="grid"``,
the surface the evaluator integrates) or the GP posterior mean's analytic gradient (``surface="exact"``,
the smooth model behind the grid); the signed-distance gradient is analytic for circles and rectangles.
A test checks all of it against finite differences.

Basis: L-BFGS runs in the heading basis, theta_k = theta_0 + sum_{j<k} u_j s t_s (a linear, invertible
change of the control variables, u_k = (theta_{k+1} - theta_k) / (s t_s)). In the control basis a change
of u_0 swings the whole rest of the plan about the start (a lever of up to 100 m) and the optimiser
crawls (docs/design/refinement.md); a heading change only shifts the rest of the plan. The bound
|u| <= u_max becomes a smooth penalty ``bound_weight`` max(|u| - (u_max - bound_margin), 0)^2, and the
result is clipped to u_max before it is verified.

Coarse-to-fine: the controls are first held constant over blocks of ``blocks[0]`` periods (the variables
are the headings at block ends, linear in between; initialised from the plan, which keeps its heading at
every block end), then over smaller blocks. The optimum of the scaled problem is then put back on the t_s
grid: the heading theta(t) of the scaled plan is sampled at multiples of t_s and each period's control is
its heading change over t_s (so |u| <= u_max still holds, and the heading matches at every grid time); a
last fixed-grid stage (s = 1, every control free) repairs the small difference. Every candidate is cut
at its first state inside the goal disk, re-verified by :meth:`~planner.model.objective.Objective.evaluate`
(the feasibility check of every planner) and kept only if it is feasible, ends in the goal disk and is
cheaper than the input plan.

Refinement cannot change the route around obstacles: it is a local method, and the zone penalty keeps
the path on its side of every obstacle. Restarts (or the lattice search) choose routes; refinement
polishes them.

Budget: a :class:`~planner.methods.budget.Budget` (checked before every evaluation) and
``RefineParams.time_limit_s``; without either, refinement is limited by
iteration counts only and is deterministic.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from planner.maps.costmap import CostMap
from planner.maps.gp import GaussianProcess, LatticeGaussianProcess, se_kernel_1d
from planner.methods.budget import Budget
from planner.methods.lbfgs import lbfgs
from planner.model import kernel
from planner.model.result import PlanResult, result_from_controls

__all__ = [
    "PenalisedObjective",
    "RefineFields",
    "RefineOutcome",
    "RefineParams",
    "refine_controls",
    "refine_result",
    "resample_to_grid",
    "signed_distance_and_gradient",
]


@dataclass(frozen=True)
class RefineParams:
    """Refinement parameters.

    blocks: coarse-to-fine block sizes (control periods) of the scaled stages; 1 frees every control.
    iterations: L-BFGS iteration limit of each scaled stage.
    polish_iterations: L-BFGS iteration limit of the final fixed-grid stage (s = 1).
    scale_bounds: bounds of the duration scale s (dimensionless).
    surface: "grid" (the bilinear map the evaluator integrates) or "exact" (the GP posterior mean).
    zone_weight: w_zone of the zone and border penalties (cost x s / m^2).
    goal_weight: w_goal of the goal penalty (cost x s / m^2).
    zone_margin: m_zone, how far (m) before the zone's edge and the border the penalty starts.
    goal_margin: m_goal, how far (m) inside the goal disk's edge the end is pulled.
    bound_weight: weight of the turn-rate bound's penalty ((cost x s) / (rad/s)^2), see below.
    bound_margin: the penalty starts at u_max - bound_margin (rad/s); the result is clipped to u_max.
    checkpoint_iterations: every this many L-BFGS iterations of a stage its iterate is checked as a
        candidate too (0: only at stage ends), so a long stage offers its progress while it runs.
    time_limit_s: an optional cap (s) on top of the budget; None: iteration-limited only.
    """

    blocks: tuple[int, ...] = (8, 2)
    iterations: int = 60
    polish_iterations: int = 40
    scale_bounds: tuple[float, float] = (0.5, 1.5)
    surface: str = "grid"
    zone_weight: float = 1e2
    goal_weight: float = 1e2
    zone_margin: float = 0.01
    goal_margin: float = 0.01
    bound_weight: float = 1e3
    bound_margin: float = 2e-3
    checkpoint_iterations: int = 25
    time_limit_s: float | None = None

    def __post_init__(self) -> None:
        if not self.blocks or any(int(b) != b or b < 1 for b in self.blocks):
            raise ValueError(f"blocks: expected positive whole numbers of periods, got {self.blocks}")
        if self.surface not in ("grid", "exact"):
            raise ValueError(f"surface: expected 'grid' or 'exact', got {self.surface!r}")
        lo, hi = self.scale_bounds
        if not 0 < lo <= 1 <= hi:
            raise ValueError(f"scale_bounds: expected 0 < lo <= 1 <= hi, got {self.scale_bounds}")
        if self.iterations < 0 or self.polish_iterations < 0:
            raise ValueError("iterations: expected >= 0")
        if self.checkpoint_iterations < 0:
            raise ValueError(f"checkpoint_iterations: expected >= 0, got {self.checkpoint_iterations}")


@dataclass(frozen=True)
class RefineFields:
    """:class:`RefineParams` as parameter fields prefixed ``refine_``, for the parameter classes of planners
    that refine (``make_planner("ce-rrt-refined", refine_iterations=100)``); same defaults and meanings.
    A subclass lists it first among its bases so that these fields come after the planner's own."""

    refine_blocks: tuple[int, ...] = (8, 2)
    refine_iterations: int = 60
    refine_polish_iterations: int = 40
    refine_scale_bounds: tuple[float, float] = (0.5, 1.5)
    refine_surface: str = "grid"
    refine_zone_weight: float = 1e2
    refine_goal_weight: float = 1e2
    refine_zone_margin: float = 0.01
    refine_goal_margin: float = 0.01
    refine_bound_weight: float = 1e3
    refine_bound_margin: float = 2e-3
    refine_checkpoint_iterations: int = 25
    refine_time_limit_s: float | None = None

    def refinement(self) -> RefineParams:
        """The :class:`RefineParams` these fields hold (its checks run here)."""
        return RefineParams(**{f.name: getattr(self, "refine_" + f.name) for f in dataclasses.fields(RefineParams)})


@dataclass
class RefineOutcome:
    """controls: the refined controls (K',) rad/s, or the input when nothing better was found; cost: their
    J (cost x s); improved: whether they differ from the input; initial_cost: the input's J; stats."""

    controls: np.ndarray
    cost: float
    improved: bool
    initial_cost: float
    stats: dict = field(default_factory=dict)


# ------------------------------------------------------------------------------------ geometry helpers
def signed_distance_and_gradient(world, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed distance d (m) to the nearest obstacle and its gradient (dd/dx, dd/dy) (unitless).

    Same distance as :meth:`~planner.model.world.World.signed_distance_xy`; the gradient is the analytic one of
    the nearest obstacle (a unit vector away from it; zero where there are no obstacles). One compiled pass
    over the points (:func:`planner.model.kernel.distance_and_gradient`).
    """
    return kernel.distance_and_gradient(world, x, y)


def _expm1_over(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """E(z) = (e^z - 1) / z and E'(z) for complex z; Taylor series where |z| < 0.01."""
    small = np.abs(z) < 1e-2
    zs = np.where(small, z, 0.0)
    zb = np.where(small, 1.0, z)
    # E = sum z^n / (n+1)!, E' = sum (n+1) z^n / (n+2)!; five terms are exact to round-off for |z| < 0.01
    e = 1.0 + zs * (1 / 2 + zs * (1 / 6 + zs * (1 / 24 + zs / 120)))
    de = 1 / 2 + zs * (1 / 3 + zs * (1 / 8 + zs * (1 / 30 + zs / 144)))
    ez = np.exp(zb)
    e_big = (ez - 1.0) / zb
    de_big = (ez * (zb - 1.0) + 1.0) / (zb * zb)
    return np.where(small, e, e_big), np.where(small, de, de_big)


# ------------------------------------------------------------------------------------ the objective
class PenalisedObjective:
    """F(u, s) of the module docstring and its exact gradient, for one scenario.

    ``surface``: "grid" or "exact" (see :class:`RefineParams`); weights in cost x s / m^2, margins in m.
    """

    def __init__(
        self,
        scenario,
        surface: str = "grid",
        zone_weight: float = 1e2,
        goal_weight: float = 1e2,
        zone_margin: float = 0.01,
        goal_margin: float = 0.01,
    ) -> None:
        self.scenario = scenario
        self.obj = scenario.objective
        self.car = scenario.car
        self.world = scenario.world
        self.surface = surface
        self.zone_weight = float(zone_weight)
        self.goal_weight = float(goal_weight)
        self.zone_margin = float(zone_margin)
        self.goal_margin = float(goal_margin)
        s = self.obj.substeps
        self.fractions = np.arange(1, s + 1) / s
        simpson = np.full(s, 2.0)
        simpson[0::2] = 4.0
        simpson[-1] = 1.0
        self.simpson = simpson
        x0, y0, th0 = (float(c) for c in scenario.start)
        self.p0 = complex(x0, y0)
        self.theta0 = th0
        self.c_start = float(self._cost(np.array([x0]), np.array([y0]))[0][0])

    # running cost C and its gradient (per s, per s per m)
    def _cost(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        obj = self.obj
        cm = obj.costmap
        if self.surface == "exact" and cm.model is not None:
            c, gx, gy = _model_value_and_gradient(cm, x, y)
        else:
            c, gx, gy = kernel.map_value_and_gradient(cm, x, y)
        c = obj.alpha + c
        if obj.phi_weight and len(self.world.obstacles):
            d, dx, dy = signed_distance_and_gradient(self.world, x, y)
            r, nu = self.world.zone_radius, self.world.nu
            with np.errstate(over="ignore"):
                logistic = 1.0 / (1.0 + np.exp(nu * (d - r / 2.0)))
            phi = np.where(d <= 0.0, 1.0, np.where(d > r, 0.0, logistic))
            dphi = np.where((d > 0.0) & (d <= r), -nu * logistic * (1.0 - logistic), 0.0)
            c = c + obj.phi_weight * phi
            gx = gx + obj.phi_weight * dphi * dx
            gy = gy + obj.phi_weight * dphi * dy
        return c, gx, gy

    def value_and_grad(self, u: np.ndarray, scale: float = 1.0) -> tuple[float, np.ndarray, float]:
        """F (cost x s), dF/du (K,) (cost x s per rad/s) and dF/ds for controls u (K,) rad/s and scale s."""
        u = np.asarray(u, dtype=float)
        ts = self.car.ts
        h = scale * ts
        value, g_th, g_a, g_s = self._core(u * h, scale)
        g_a = g_a + np.concatenate([np.cumsum(g_th[::-1])[::-1][1:], [0.0]])  # theta_k depends on a_{j<k}
        return value, g_a * h, g_s + float(np.dot(g_a, u)) * ts

    def value_and_grad_headings(
        self, theta: np.ndarray, scale: float = 1.0, bound_weight: float = 0.0, bound: float | None = None
    ) -> tuple[float, np.ndarray, float]:
        """F in the heading basis: theta (K,) the headings (rad) at the ends of the K periods (the start's is
        fixed), so u_k = (theta_{k+1} - theta_k) / (s t_s). Adds bound_weight sum max(|u| - bound, 0)^2
        ((cost x s) / (rad/s)^2; ``bound`` rad/s, default u_max) in place of box bounds on u. Returns F,
        dF/dtheta (K,) and dF/ds."""
        theta = np.asarray(theta, dtype=float)
        ts = self.car.ts
        h = scale * ts
        a = np.diff(np.concatenate([[self.theta0], theta]))
        value, g_th, g_a, g_s = self._core(a, scale)
        if bound_weight:
            lim = self.car.max_turn_rate if bound is None else bound
            excess = np.maximum(np.abs(a) / h - lim, 0.0)
            if excess.any():
                value += bound_weight * float(np.sum(excess**2))
                g_a = g_a + 2.0 * bound_weight * excess * np.sign(a) / h
                g_s -= 2.0 * bound_weight * float(np.sum(excess * np.abs(a))) / (h * scale)
        grad = g_a.copy()
        grad[:-1] += g_th[1:] - g_a[1:]
        return value, grad, g_s

    def _core(self, a: np.ndarray, scale: float) -> tuple[float, np.ndarray, np.ndarray, float]:
        """F for heading changes a (K,) rad per period of scale t_s; direct partials: dF/dtheta_k (heading
        at the start of period k, others fixed), dF/da_k (others fixed) and dF/ds at fixed a."""
        ts, v = self.car.ts, self.car.speed
        n_sub = len(self.fractions)
        f = self.fractions
        h = scale * ts  # period duration (s)
        big_l = v * h  # period arc length (m)
        theta = self.theta0 + np.concatenate([[0.0], np.cumsum(a)])  # (K+1,)
        e_th = np.exp(1j * theta[:-1])  # (K,)
        z = 1j * a[:, None] * f  # (K, S)
        e_z, de_z = _expm1_over(z)
        rot = big_l * f * e_th[:, None]  # (K, S)
        o = rot * e_z  # node offsets from the period start
        p_start = self.p0 + np.concatenate([[0.0], np.cumsum(o[:, -1])])  # P_0..P_K
        q = p_start[:-1, None] + o  # (K, S) nodes
        qx, qy = q.real, q.imag
        c, cgx, cgy = self._cost(qx, qy)
        k = len(a)
        wts = np.broadcast_to(self.simpson, (k, n_sub)).copy()
        wts[:-1, -1] += 1.0  # a period's end is also the next period's first node
        unit = h / (3.0 * n_sub)
        integral = unit * (float(np.sum(wts * c)) + self.c_start)
        value = integral
        g = unit * wts * (cgx + 1j * cgy)  # adjoint of the nodes (complex: dF/dx + i dF/dy)
        if self.zone_weight:
            wz, mz = self.zone_weight, self.zone_margin
            if len(self.world.obstacles):
                d, ddx, ddy = signed_distance_and_gradient(self.world, qx, qy)
                viol = np.maximum(self.world.zone_radius + mz - d, 0.0)
                if viol.any():
                    value += wz * float(np.sum(viol * viol))
                    g = g - 2.0 * wz * viol * (ddx + 1j * ddy)
            x0, x1, y0, y1 = self.world.free_extent  # the workspace less its border margin
            lo_x, hi_x = np.maximum(x0 + mz - qx, 0.0), np.maximum(qx - (x1 - mz), 0.0)
            lo_y, hi_y = np.maximum(y0 + mz - qy, 0.0), np.maximum(qy - (y1 - mz), 0.0)
            value += wz * float(np.sum(lo_x**2 + hi_x**2 + lo_y**2 + hi_y**2))
            g = g + 2.0 * wz * ((hi_x - lo_x) + 1j * (hi_y - lo_y))
        g_end = 0.0j
        if self.goal_weight:
            diff = p_start[-1] - complex(*self.scenario.goal)
            dist = abs(diff)
            excess = max(dist - (self.scenario.goal_radius - self.goal_margin), 0.0)
            if excess > 0:
                value += self.goal_weight * excess**2
                g_end = 2.0 * self.goal_weight * excess * diff / dist
        # adjoint of P_k (k = 0..K), then of each period's end offset d_j = o[j, -1]: sum over k > j
        g_p = np.concatenate([g.sum(axis=1), [g_end]])
        g_d = np.cumsum(g_p[::-1])[::-1][1:]  # (K,): sum_{k >= j+1} g_p[k]
        g_o = g.copy()
        g_o[:, -1] += g_d

        def re_dot(x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
            return x1.real * x2.real + x1.imag * x2.imag

        g_theta = re_dot(g_o, 1j * o).sum(axis=1)  # (K,)
        g_a = re_dot(g_o, rot * (1j * f) * de_z).sum(axis=1)
        g_len = float(re_dot(g_o, o).sum()) / big_l
        return value, g_theta, g_a, (g_len * v + integral / h) * ts


def _model_value_and_gradient(cm, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The map's exact model (GP posterior mean, normalised like the grid) and its analytic gradient."""
    model = cm.model
    shape = np.shape(x)
    px, py = np.ravel(x), np.ravel(y)
    if isinstance(model, CostMap):
        val = model.values_xy(px, py)
        grad = model.gradient(np.stack([px, py], axis=-1))
        gx, gy = grad[:, 0], grad[:, 1]
    elif isinstance(model, LatticeGaussianProcess):
        l2, sf2 = model.hyper.length_scale2, model.hyper.sigma_f2
        ky = se_kernel_1d(py, model.ys, l2)  # (N, ny)
        kx = se_kernel_1d(px, model.xs, l2)  # (N, nx)
        dky = ky * (model.ys[None, :] - py[:, None]) / l2
        dkx = kx * (model.xs[None, :] - px[:, None]) / l2
        kw = ky @ model.weights  # (N, nx)
        val = model.prior_mean + sf2 * np.sum(kw * kx, axis=1)
        gx = sf2 * np.sum(kw * dkx, axis=1)
        gy = sf2 * np.sum((dky @ model.weights) * kx, axis=1)
    elif isinstance(model, GaussianProcess):
        l2, sf2 = model.hyper.length_scale2, model.hyper.sigma_f2
        ddx = model.sites[None, :, 0] - px[:, None]
        ddy = model.sites[None, :, 1] - py[:, None]
        kw = np.exp(-(ddx**2 + ddy**2) / (2 * l2)) * model.weights[None, :]
        val = model.prior_mean + sf2 * kw.sum(axis=1)
        gx = sf2 * (kw * ddx).sum(axis=1) / l2
        gy = sf2 * (kw * ddy).sum(axis=1) / l2
    else:
        raise TypeError(f"surface='exact': unsupported cost-map model {type(model).__name__}")
    sc = cm.scale
    return ((sc * val + cm.offset).reshape(shape), (sc * gx).reshape(shape), (sc * gy).reshape(shape))


# ------------------------------------------------------------------------------------ grid and cut
def resample_to_grid(u: np.ndarray, scale: float, ts: float) -> np.ndarray:
    """Controls (K',) at period t_s (s) from controls u (K,) at period scale t_s: each new control is the
    heading change of the scaled plan over its period / t_s; K' = ceil(K scale) (the end extends straight)."""
    u = np.asarray(u, dtype=float)
    h = scale * ts
    t_old = h * np.arange(len(u) + 1)
    theta = np.concatenate([[0.0], np.cumsum(u * h)])
    k_new = max(1, math.ceil(len(u) * scale - 1e-9))
    theta_new = np.interp(ts * np.arange(k_new + 1), t_old, theta)
    return np.diff(theta_new) / ts


def _cut_and_check(scenario, u: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Cut u at its first state inside the goal disk; (controls, J) if feasible and in the goal, else None."""
    obj = scenario.objective
    u_max = scenario.car.max_turn_rate
    u = np.clip(np.asarray(u, dtype=float), -u_max, u_max)
    ev = kernel.evaluate(
        obj, np.array(scenario.start), u, stop_at_infeasible=True, stop_at_goal=True, keep_states=False
    )
    n = int(ev.goal_state[0])
    if n < 0:  # never entered the goal disk, or left the free space before it
        return None
    return u[:n].copy(), float(ev.cost[0])


# ------------------------------------------------------------------------------------ the stages
def _stage(
    fun: PenalisedObjective,
    u: np.ndarray,
    scale: float,
    block: int,
    free_scale: bool,
    scale_bounds: tuple[float, float],
    iterations: int,
    bound_weight: float,
    bound: float,
    deadline,
    checkpoint=None,
    checkpoint_iterations: int = 0,
) -> tuple[np.ndarray, float, int, bool]:
    """One L-BFGS stage (:func:`lbfgs`) in the heading basis, on controls held constant over blocks of
    ``block`` periods (variables: the headings at block ends, linear in between), and on the scale if
    ``free_scale``. ``checkpoint(u, scale)``: called with the iterate's controls and scale every
    ``checkpoint_iterations`` iterations (when both are given). Returns the controls, the scale, the
    iterations and whether ``deadline`` stopped it."""
    k = len(u)
    ts = fun.car.ts
    h0 = scale * ts
    theta_full = fun.theta0 + np.concatenate([[0.0], np.cumsum(u * h0)])  # (K+1,)
    knots = np.unique(np.append(np.arange(0, k, block), k))  # block ends, 0 and K included
    idx = np.arange(1, k + 1)
    right = np.searchsorted(knots, idx)  # knot at or after each period end
    left = right - 1
    w = (idx - knots[left]) / (knots[right] - knots[left])
    n_z = len(knots) - 1
    z0 = theta_full[knots[1:]]
    sc_unit = 1.0 / max(k, 1) ** 0.5  # the scale's variable is s / c: gradients of like size

    def expand(x: np.ndarray) -> tuple[np.ndarray, float]:
        full = np.concatenate([[fun.theta0], x[:n_z]])
        return (1.0 - w) * full[left] + w * full[right], (x[n_z] * sc_unit if free_scale else scale)

    def f(x: np.ndarray) -> tuple[float, np.ndarray]:
        th, ss = expand(x)
        val, g_th, g_s = fun.value_and_grad_headings(th, ss, bound_weight, bound)
        gz = (np.bincount(left, (1.0 - w) * g_th, minlength=n_z + 1) + np.bincount(right, w * g_th, minlength=n_z + 1))[
            1:
        ]
        if free_scale:
            gz = np.append(gz, g_s * sc_unit)
        return val, gz

    x0 = np.append(z0, scale / sc_unit) if free_scale else z0
    lower = np.full(len(x0), -np.inf)
    upper = np.full(len(x0), np.inf)
    if free_scale:
        lower[-1], upper[-1] = scale_bounds[0] / sc_unit, scale_bounds[1] / sc_unit
    u_max = fun.car.max_turn_rate

    def controls_of(x: np.ndarray) -> tuple[np.ndarray, float]:
        th, ss = expand(np.asarray(x, dtype=float))
        uu = np.diff(np.concatenate([[fun.theta0], th])) / (ss * ts)
        return np.clip(uu, -u_max, u_max), float(ss)

    def on_iteration(x: np.ndarray, it: int) -> None:
        if it % checkpoint_iterations == 0 and it < iterations and np.all(np.isfinite(x)):
            checkpoint(*controls_of(x))

    every = on_iteration if checkpoint is not None and checkpoint_iterations > 0 else None
    x, _, nit, status = lbfgs(f, x0, lower, upper, int(iterations), deadline, on_iteration=every)
    if not np.all(np.isfinite(x)):
        x = x0
    uu, ss = controls_of(x)
    return uu, ss, int(nit), status == "stopped"


class _Stopper:
    """The refinement's deadline test, asked before every evaluation of F: True once the budget (and
    ``time_limit_s``) would be over before one more evaluation and the closing work are done. The closing
    work (cutting, checking and scoring the result: the caller's :func:`result_from_controls` too) is
    taken as ``closing_s`` (s, measured by the caller: twice the input's scoring time); one evaluation as
    twice the longest recent gap between two asks. So a refinement ends before its budget, under load too
    (the gaps grow with it), instead of overrunning it by an iteration's line search."""

    def __init__(self, budget, time_limit_s: float | None, closing_s: float) -> None:
        self.budget = budget
        self.time_limit_s = time_limit_s
        self.closing_s = float(closing_s)
        self.t0 = time.perf_counter()
        self.last = budget.elapsed() if budget is not None else 0.0
        self.step = 0.0

    def __call__(self) -> bool:
        if self.time_limit_s is not None and time.perf_counter() - self.t0 >= self.time_limit_s:
            return True
        if self.budget is None or self.budget.seconds is None:
            return False
        now = self.budget.elapsed()
        self.step = max(now - self.last, 0.9 * self.step)  # a slowly forgotten maximum
        self.last = now
        return bool(self.budget.expired(ahead_s=2.0 * self.step + self.closing_s))


def refine_controls(
    scenario,
    controls: np.ndarray,
    budget: Budget | None = None,
    params: RefineParams | None = None,
    *,
    partial: bool = True,
    on_improve=None,
    repair: bool = False,
) -> RefineOutcome:
    """Refine one plan's controls (K,) rad/s; see the module docstring.

    Returns the input unchanged (``improved`` False) when it is not a feasible plan that reaches the goal,
    or when no candidate is feasible and cheaper. Stops within ``budget`` (and ``params.time_limit_s``):
    the deadline is tested before every evaluation of F, with the time one more evaluation and the closing
    work take (:class:`_Stopper`). ``partial``: when the deadline stops a stage, still consider the stage's
    last iterate (True, the default), or drop it (False: then the result depends only on the work finished
    before the deadline was first seen, what an anytime planner's curve needs). ``on_improve(controls,
    cost)``: called each time a cheaper candidate is found. ``repair``: also take an input that is not
    feasible or does not reach the goal disk (e.g. a tracked path that cut a zone's corner): the penalties
    push it out of the zones and into the goal disk, and any feasible candidate is an improvement.
    """
    p = params if params is not None else RefineParams()
    t0 = time.perf_counter()
    tb0 = budget.elapsed() if budget is not None else 0.0
    u0 = np.asarray(controls, dtype=float).ravel()
    obj = scenario.objective
    stats: dict = {"refine_stages": [], "refine_candidates": 0}
    base = obj.plan_metrics(np.array(scenario.start), u0) if len(u0) else None
    usable = base is not None and ((base.feasible and base.reached_goal) or (repair and np.isfinite(base.cost)))
    if not usable:
        stats["refine_status"] = "input not a feasible plan"
        stats["refine_time_s"] = time.perf_counter() - t0
        return RefineOutcome(
            u0, float(base.cost) if base else float("nan"), False, float(base.cost) if base else float("nan"), stats
        )
    scoring_s = (budget.elapsed() - tb0) if budget is not None else 0.0
    deadline = _Stopper(budget, p.time_limit_s, 2.0 * scoring_s)

    fun = PenalisedObjective(scenario, p.surface, p.zone_weight, p.goal_weight, p.zone_margin, p.goal_margin)
    best_u, best_cost = u0, float(base.cost) if base.feasible and base.reached_goal else math.inf
    ts = scenario.car.ts
    bound = scenario.car.max_turn_rate - p.bound_margin

    def consider(u_grid: np.ndarray, label: str) -> None:
        nonlocal best_u, best_cost
        stats["refine_candidates"] += 1
        got = _cut_and_check(scenario, u_grid)
        stats["refine_stages"][-1]["cost"] = None if got is None else got[1]
        if got is not None and got[1] < best_cost:
            best_u, best_cost = got
            stats["refine_best_stage"] = label
            if on_improve is not None:
                on_improve(best_u, best_cost)

    u, scale = u0.copy(), 1.0
    status = "done"
    for block in p.blocks:
        if deadline():
            status = "budget expired"
            break
        b = min(int(block), len(u))
        stats["refine_stages"].append({"block": b, "iterations": 0, "scale": scale, "cost": None})
        u, scale, nit, stopped = _stage(
            fun,
            u,
            scale,
            b,
            True,
            p.scale_bounds,
            p.iterations,
            p.bound_weight,
            bound,
            deadline,
            lambda uc, sc, b=b: consider(resample_to_grid(uc, sc, ts), f"block {b} checkpoint"),
            p.checkpoint_iterations,
        )
        stats["refine_stages"][-1].update(iterations=nit, scale=scale)
        if stopped:
            status = "budget expired"
        if partial or not stopped:
            consider(resample_to_grid(u, scale, ts), f"block {b}")
        if stopped:
            break
    # the fixed-grid stage polishes the better of: the last scaled stage on the grid, the best so far
    if status == "done" and p.polish_iterations and not deadline():
        grid_u = resample_to_grid(u, scale, ts)
        got = _cut_and_check(scenario, grid_u)
        start_u = got[0] if got is not None else best_u
        stats["refine_stages"].append({"block": 1, "iterations": 0, "scale": 1.0, "cost": None})
        u_pol, _, nit, stopped = _stage(
            fun,
            start_u,
            1.0,
            1,
            False,
            p.scale_bounds,
            p.polish_iterations,
            p.bound_weight,
            bound,
            deadline,
            lambda uc, sc: consider(uc, "grid polish checkpoint"),
            p.checkpoint_iterations,
        )
        stats["refine_stages"][-1]["iterations"] = nit
        if stopped:
            status = "budget expired"
        if partial or not stopped:
            consider(u_pol, "grid polish")
    elif status == "done" and p.polish_iterations and deadline():
        status = "budget expired"
    improved = best_u is not u0
    stats.update(
        refine_status=status,
        refine_time_s=time.perf_counter() - t0,
        refine_improved=improved,
        unrefined_cost=float(base.cost),
    )
    return RefineOutcome(best_u, best_cost if improved else float(base.cost), improved, float(base.cost), stats)


def refine_result(
    scenario,
    result: PlanResult,
    budget: Budget | None = None,
    params: RefineParams | None = None,
    name: str | None = None,
    planner_params: dict | None = None,
) -> PlanResult:
    """Refine a planner's successful :class:`PlanResult` within ``budget``.

    The new result is scored by :func:`~planner.planners.base.result_from_controls` like every planner's
    and keeps the input's tree, extras and stats (plus the refinement's: ``refined``, ``unrefined_cost``,
    ``refine_time_s``, ...); ``name`` and ``planner_params`` replace the input's when given. An unsuccessful
    result is returned as is.
    """
    if not result.success:
        return result
    out = refine_controls(scenario, result.controls, budget, params)
    stats = dict(result.stats)
    stats.update(out.stats)
    stats["refined"] = out.improved
    return result_from_controls(
        name or result.planner,
        planner_params if planner_params is not None else result.params,
        scenario,
        out.controls,
        stats=stats,
        tree=result.tree,
        extras=result.extras,
    )
