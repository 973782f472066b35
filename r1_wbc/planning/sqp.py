"""A Gauss–Newton SQP for constrained nonlinear least squares, its QPs solved through qpsolvers (OSQP by default).

The problem: ``min_x ‖r(x)‖²`` subject to ``lbg ≤ g(x) ≤ ubg`` and ``lbx ≤ x ≤ ubx``, given ``r``, ``g`` and their
Jacobians ``J`` and ``G`` at any ``x`` (the goal solver's come from CasADi). Each iteration solves the QP in the
step ``d``

    min ½·dᵀ(JᵀJ + λ·diag(JᵀJ))·d + (Jᵀr)ᵀ·d
    s.t. lbg − g ≤ G·d ≤ ubg − g,   max(lbx − x, −Δ) ≤ d ≤ min(ubx − x, Δ)

(the Gauss–Newton model of the cost, damped by ``λ`` in Marquardt's scaling; the constraints linearised; a box
trust region ``Δ``). If the linearised constraints have no solution (a constraint violated by more than one step
can mend), the violated ones are asked only not to get worse. The step is taken with a backtracking line search on
the merit ``φ(x) = ‖r(x)‖² + μ·Σ violation(g(x))`` (ℓ1, with ``μ`` :data:`PENALTY`), and the iteration stops when
the step is below ``step_tolerance`` (rad) or the merit falls by less than ``decrease_tolerance·(1 + φ)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import qpsolvers
import scipy.sparse as sparse

PENALTY = 1e4  # μ: merit per unit of constraint violation (m of clearance, N·m of torque)
ITERATION_LIMIT = "iteration limit"  # the status of a solve that ran out of iterations
SPARSE_SOLVERS = ("osqp",)  # the others take dense matrices
QP_OPTIONS = {"osqp": {"eps_abs": 1e-5, "eps_rel": 1e-5, "max_iter": 10000, "polish": False, "verbose": False}}


@dataclass(frozen=True)
class SQPResult:
    """The last iterate ``x``, its cost ``‖r(x)‖²`` and largest constraint violation, and the iterations taken."""

    x: np.ndarray
    cost: float
    violation: float
    iterations: int
    status: str


def _violation(g: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> np.ndarray:
    return np.maximum(lbg - g, 0.0) + np.maximum(g - ubg, 0.0)


class GaussNewtonSQP:
    """Solves the problem of the module docstring; ``qp_solver``: any solver qpsolvers knows (``"osqp"``,
    ``"daqp"``, ...)."""

    def __init__(self, damping: float = 1e-3, trust_region: float = 0.5, max_iterations: int = 60,
                 step_tolerance: float = 1e-5, decrease_tolerance: float = 1e-4, qp_solver: str = "osqp") -> None:
        self.damping, self.trust_region, self.qp_solver = damping, trust_region, qp_solver
        self.max_iterations, self.step_tolerance = max_iterations, step_tolerance
        self.decrease_tolerance = decrease_tolerance
        self.evaluations = 0  # linearisations so far, line searches included (a machine-independent cost)

    def solve(self, linearise: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
              x0: np.ndarray, lbx: np.ndarray, ubx: np.ndarray, lbg: np.ndarray, ubg: np.ndarray,
              max_iterations: int | None = None) -> SQPResult:
        """From ``x0``; ``linearise(x) → (r, J, g, G)`` at ``x``; at most ``max_iterations`` iterations (default: the
        solver's). Status :data:`ITERATION_LIMIT` means it stopped there: solving again from the result goes on where it
        stopped (the iterate is the whole state)."""

        def merit(x: np.ndarray) -> tuple[float, float, float, tuple]:
            """``(φ(x), ‖r(x)‖², largest violation, the linearisation at x)``."""
            model = linearise(x)
            self.evaluations += 1
            r, g = model[0], model[2]
            violation = _violation(g, lbg, ubg)
            cost = float(r @ r)
            return cost + PENALTY * float(violation.sum()), cost, float(violation.max(initial=0.0)), model

        x = np.clip(np.asarray(x0, float), lbx, ubx)
        status = ITERATION_LIMIT
        current = merit(x)
        iterations = 0
        for iterations in range(1, (self.max_iterations if max_iterations is None else max_iterations) + 1):
            r, jacobian, g, constraint_jacobian = current[3]
            normal = jacobian.T @ jacobian
            hessian = normal + np.diag(self.damping * np.diag(normal) + 1e-9)
            gradient = jacobian.T @ r
            lower = np.maximum(lbx - x, -self.trust_region)
            upper = np.minimum(ubx - x, self.trust_region)
            step = None
            for relax in (False, True):
                low, high = lbg - g, ubg - g
                if relax:  # the violated constraints: only not worse
                    low, high = np.minimum(low, 0.0), np.maximum(high, 0.0)
                finite_low, finite_high = np.isfinite(low), np.isfinite(high)
                rows = np.vstack([-constraint_jacobian[finite_low], constraint_jacobian[finite_high]])
                bounds = np.concatenate([-low[finite_low], high[finite_high]])
                dense = self.qp_solver not in SPARSE_SOLVERS
                step = qpsolvers.solve_qp(hessian if dense else sparse.csc_matrix(hessian), gradient,
                                          rows if dense else sparse.csc_matrix(rows), bounds, lb=lower, ub=upper,
                                          solver=self.qp_solver, **QP_OPTIONS.get(self.qp_solver, {}))
                if step is not None and np.isfinite(step).all():
                    break
                step = None
            if step is None:
                status = "QP failed"
                break
            alpha = 1.0
            while alpha > 1e-3:
                candidate = np.clip(x + alpha * step, lbx, ubx)
                trial = merit(candidate)
                if trial[0] < current[0]:
                    break
                alpha *= 0.5
            else:
                status = "converged (no decrease along the step)"
                break
            decrease = current[0] - trial[0]
            x, current = candidate, trial
            if (np.abs(alpha * step).max() < self.step_tolerance
                    or decrease < self.decrease_tolerance * (1.0 + current[0])):
                status = "converged"
                break
        return SQPResult(x, current[1], current[2], iterations, status)
