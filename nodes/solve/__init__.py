"""Heights from a gradient field: the screened Poisson solve of the paper's section 6.

The paper's energy, equation (variational), discretised on the pixel grid::

    E(z) = sum over edges e = (p, q) of (z_q - z_p - g_e)^2  +  lambda^2 sum over foreground p of (z_p - h_p)^2

Edges join 4-neighbouring pixels. ``g_e`` is the gradient component along the edge (gx for a step
toward +x = the next column, gy for a step toward +y = the previous row), sampled at the edge's
midpoint as the mean of the two pixels' samples. Which edges count depends on the boundary:

* ``zero`` (the paper's choice, a perfectly flat background): z = 0 on background pixels and
  outside the image; every edge with at least one foreground end counts, and an edge from a
  foreground pixel to the background uses the foreground pixel's gradient sample alone.
* ``free`` (natural boundary): only edges between two foreground pixels count. With lambda = 0 each
  4-connected foreground component is fixed to a zero mean; with lambda > 0 the h term fixes it.

Setting dE/dz = 0 gives the normal equations ``(L + lambda^2 I) z = lambda^2 h - div g``, the
discrete screened Poisson equation, equation (screened), where L is the graph Laplacian of the
counted edges (with the Dirichlet edges of ``zero`` on its diagonal) and ``div g`` the net outward
edge gradient of each pixel. A height field z sampled on the grid and its gradient integrate back
to z up to the second-order error of the edge midpoint rule.

Solvers, chosen by measurement (bench/bench_solve.py):

* whole image foreground: exact fast solvers, O(N log N): a type-I sine transform along x with
  tridiagonal solves along y (zero), a type-II cosine transform (free);
* any other mask: conjugate gradients preconditioned by a geometric multigrid V-cycle on the
  masked grid (vertex-centred coarsening by 2, bilinear interpolation restricted to foreground
  pixels, Galerkin coarse operators, which stay 9-point stencils; symmetric Gauss-Seidel
  smoothing; a Cholesky factor on the coarsest grid, singular columns dropped). For the free
  boundary with lambda > 0 the cycle is balanced with the constant of every 4-connected
  component (small components would otherwise converge one CG step at a time). Its cost grows
  linearly with the pixel count; kernels are compiled with numba.

Two cores at once: every grid of 32,768 active points or more is smoothed in 2 or 4 row bands
of equal points, split by single rows (``multigrid._row_parts``). No stencil joins two bands, so
their sweeps run side by side, and the separator rows follow (on the way up they come first):
Gauss-Seidel in another order of the points, which smooths as well (the same iteration counts
on every system of ``bench/bench_solve.py``) and keeps the V-cycle symmetric. The residual, the
restriction and the prolongation run in row bands, the conjugate gradients' vector steps in 8
fixed pieces of the rows, their sums added in order. The bands and pieces follow from the grid
alone, so a solve gives the same bytes on one thread or two. Measured alternately with the
sequential smoother on this 2-core machine: 0.6 to 0.8 of its time (1024^2, 54 % mask, lambda
0.05: 0.13 -> 0.09-0.10 s; 2048^2: 0.49 -> 0.31-0.36 s; the lion's solve with a kept hierarchy
0.18-0.19 -> 0.14-0.15 s); not half, as the sweeps are bound by memory more than by arithmetic.

The iterative solve stops at a relative residual ``tol`` (1e-6 by default) and reports through
``info``; ``bench/bench_solve.py`` compares it with pyamg on the same system.

For the studio, which solves the same mask again after every upstream change: the multigrid
hierarchy (coarse operators, Cholesky factor, work arrays) depends on the mask, the boundary and
lambda only, so it is kept in process (:mod:`nodes.recent`) and a solve with a new gradient
reuses it (a solve of another system lets the kept ones go before building its own, so that its
arrays take their memory rather than pages new to the process: on this virtual machine a new
page's first touch cost the lion's solve 0.1 to 0.3 s of system time after each lambda change); the result is the cold solve's bit for bit (it is the same computation),
and the setup (0.03 s of the lion scan's 0.2 s at 1655 x 1024) is skipped. On the finest grid
the first sweep of a cycle starts from zero without clearing the array and leaves the residual
behind it, and the last sweep adds the coarse correction row by row just ahead of itself (two
passes over the largest grid fewer per cycle), and each Gauss-Seidel sweep adds the neighbour
it has just computed last, shortening its dependency chain; the conjugate gradients' work
vectors are kept with the hierarchy too. Measured on the lion (702,699 foreground pixels, 6
iterations), CPU time on the shared machine: a cycle 22-24 ms -> 19.5-21 ms, a solve of the
same mask with a new gradient 0.25 s -> 0.20 s (demo scene at 1024 px: 0.17 s -> 0.15 s); the
kernels are memory-bound there, so the fused passes save less than their count suggests. The
heights are the same float32 values as before these changes for lambda 0.05 with the zero
boundary (the demo recipe), and within one float32 rounding elsewhere. Warm starts from the
previous solution are not used: the result would depend on what was solved before.
"""

from .assembly import system_matrix, system_rhs
from .cg import component_mean_zero
from .multigrid import Multigrid
from .node import solve_node
from .poisson import screened_poisson

__all__ = ["Multigrid", "component_mean_zero", "screened_poisson", "solve_node",
           "system_matrix", "system_rhs"]
