"""Heights from a gradient field: the screened Poisson solve of the paper's section 6.

The paper's energy, equation (variational), discretised on the pixel grid::

    E(z) = sum over edges e = (p, q) of (z_q - z_p - g_e)^2  +  lambda^2 sum over foreground p of (z_p - h_p)^2

Edges join 4-neighbouring pixels. ``g_e`` is the gradient component along the edge (gx for a step
toward +x = the next column, gy for a step toward +y = the previous row: docs/conventions.md),
the mean of the two pixels' samples (a sampled z and its gradient integrate back to z up to the
midpoint rule's second-order error). With the boundary ``zero`` (the paper's choice, a flat
background) z = 0 on the background and outside the image, and every edge with a foreground end
counts (toward the background with the foreground pixel's sample alone); with ``free`` only
edges between two foreground pixels count, and with lambda = 0 each 4-connected component is
fixed to a zero mean. dE/dz = 0 gives ``(L + lambda^2 I) z = lambda^2 h - div g``, the discrete
screened Poisson equation (screened), L the graph Laplacian of the counted edges (with the
Dirichlet edges of ``zero`` on its diagonal) and ``div g`` each pixel's net outward gradient.

Solvers, chosen by measurement (bench/bench_solve.py): a whole foreground has exact O(N log N)
solvers, a type-I sine transform along x with tridiagonal solves along y (``zero``) or a type-II
cosine transform (``free``); any other mask, conjugate gradients preconditioned by a geometric
multigrid V-cycle on the masked grid (vertex-centred coarsening by 2, bilinear interpolation
restricted to the foreground, Galerkin coarse operators, symmetric Gauss-Seidel smoothing, a
Cholesky factor on the coarsest grid; for ``free`` with lambda > 0 balanced with the constant of
every component), stopped at a relative residual ``tol`` (1e-6) and reported through ``info``.

Grids of at least ``2 * multigrid.BAND_POINTS`` active points are smoothed in row bands side by
side, split by single separator rows, and the conjugate gradients' vector steps run in 8 fixed
pieces summed in order: both follow from the grid alone, so a solve gives the same bytes on one
thread or two. The multigrid hierarchy depends on the mask, the boundary and lambda only, so it
is kept in process (nodes/recent.py) for the next solve of the same mask (the studio's), which
gives the cold solve's result bit for bit. No warm start from a previous solution: the result
would depend on what was solved before.
"""

from .assembly import system_matrix, system_rhs
from .cg import component_mean_zero
from .multigrid import Multigrid
from .node import solve_node
from .poisson import NonFinite, screened_poisson

__all__ = ["Multigrid", "NonFinite", "component_mean_zero", "screened_poisson", "solve_node",
           "system_matrix", "system_rhs"]
