"""Implicit differentiation of the box-QP solution (the torch backend's backward pass).

At the solution U* with free set F and active set A (entries at a bound), the KKT
conditions on F read :math:`\\mathcal H_{FF} U_F + \\mathcal H_{FA} U_A + q_F = 0` and
:math:`U_A` equals its bound. Differentiating, for an upstream gradient v = dL/dU:

.. math::

    \\mathcal H_{FF} w_F = v_F, \\; w_A = 0, \\qquad
    \\frac{dL}{dq} = -w, \\qquad
    \\frac{dL}{d\\mathcal H} = -\\tfrac12 (w U^{*\\top} + U^* w^\\top), \\qquad
    \\frac{dL}{d l_i} = (v - \\mathcal H w)_i \\text{ at the lower bound, likewise } u_i

(strict complementarity assumed, as in OptNet / cvxpylayers). Gradients with respect to
the state, reference, cost weights and model matrices follow by autograd through the
condensation, which is plain torch.
"""

from __future__ import annotations

import torch

from tkoop.control.box_qp import BoxQP, masked_solve


class BoxQPFunction(torch.autograd.Function):
    """U* = argmin_{l <= U <= u} 1/2 U^T H U + q^T U, differentiable in H, q, l, u."""

    @staticmethod
    def forward(ctx, hessian: torch.Tensor, q: torch.Tensor, lower: torch.Tensor,
                upper: torch.Tensor, solver: BoxQP, warm_start: torch.Tensor | None
                ) -> torch.Tensor:
        per_row = lower.ndim == 2
        solution = solver.solve(q.detach(), warm_start=warm_start,
                                lower=lower if per_row else None,
                                upper=upper if per_row else None)
        U = solution.U
        span = (upper - lower).clamp_min(1e-12)
        at_low = (U - lower) <= 1e-9 * span
        at_up = (upper - U) <= 1e-9 * span
        ctx.save_for_backward(hessian, U, at_low, at_up)
        ctx.solution = solution
        ctx.shared_bounds = not per_row
        return U

    @staticmethod
    def backward(ctx, grad_U: torch.Tensor):
        hessian, U, at_low, at_up = ctx.saved_tensors
        free = ~(at_low | at_up)
        w = masked_solve(hessian, free, grad_U)
        grad_q = -w
        grad_h = -0.5 * (w.T @ U + U.T @ w)
        residual = grad_U - w @ hessian
        grad_lower = torch.where(at_low, residual, torch.zeros_like(residual))
        grad_upper = torch.where(at_up & ~at_low, residual, torch.zeros_like(residual))
        if ctx.shared_bounds:
            grad_lower, grad_upper = grad_lower.sum(0), grad_upper.sum(0)
        return grad_h, grad_q, grad_lower, grad_upper, None, None
