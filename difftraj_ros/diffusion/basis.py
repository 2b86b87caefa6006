"""A smooth trajectory basis: clamped uniform B-splines over the K nodes, decoded by one fixed matrix.

A trajectory channel ``x (K,)`` on the nodes ``u_k = k / (K − 1)`` is smooth by construction when it is
``x = B c`` with ``c (P,)`` control points and ``B (K, P)`` the clamped B-spline basis of degree ``d``
(Cox–de Boor recursion, knots ``0 … 0, 1/(P−d), …, 1 … 1`` with ``d + 1`` copies at each end). Clamped, the
curve passes through its first and last control points (``B[0] = e_0``, ``B[K−1] = e_{P−1}``) and lies in
the convex hull of its control points, as Motion Planning Diffusion's splines (Carvalho et al.).

Only the **state** channels are smoothed: they integrate the dynamics, while the thrust of a minimum-time
descent is bang-bang. Each state group (r, v, q, ω, m) has its own number of control points
(:data:`STATE_GROUPS`), the fewest that fit the optima: on 3,249 free-site optima the RMS fit error per
channel, in units of its IQR, is at most 0.007 for r and m with 6 points, 0.025 for v with 10 and 0.037 for q
and ω with 12 (the thrust with 12 would be off by up to 1.0). Two linear maps along the node axis, applied
to each state group of a batch ``(N, K, C)``, the thrust passed through:

- :meth:`SplineBasis.project` — the least-squares projection ``Π = B (BᵀB)⁻¹ Bᵀ`` (``(K, K)``, symmetric,
  ``Π² = Π``): the nearest smooth trajectory;
- :meth:`SplineBasis.project_known` — the nearest smooth trajectory that passes exactly through the known
  entries (inpainting: node 0, the touchdown): ``min ‖B c − x‖²`` s.t. ``B_M c = x_M`` for the known nodes M
  of each channel, solved by its KKT system once per distinct node mask.
"""

import functools

import numpy as np
import torch

from difftraj_ros.core import layout as L


def bspline_matrix(horizon, points, degree):
    """``B (horizon, points)`` float64: the clamped uniform B-spline basis of ``degree`` at ``u_k = k/(K−1)``.
    Each row sums to 1; the first and last rows are unit vectors (the curve interpolates its end points)."""
    if not 1 <= degree < points <= horizon:
        raise ValueError(f"need 1 <= degree < control points <= horizon, got degree {degree}, "
                         f"{points} control points, horizon {horizon}")
    inner = np.linspace(0.0, 1.0, points - degree + 1)
    knots = np.concatenate([np.zeros(degree), inner, np.ones(degree)])
    u = np.linspace(0.0, 1.0, horizon)
    # Degree 0: the indicator of each knot span; the last span is closed so that u = 1 belongs to it.
    basis = np.zeros((horizon, len(knots) - 1))
    for i in range(len(knots) - 1):
        if knots[i] < knots[i + 1]:
            basis[:, i] = (u >= knots[i]) & ((u < knots[i + 1]) | ((u == 1.0) & (knots[i + 1] == 1.0)))
    for p in range(1, degree + 1):
        nxt = np.zeros((horizon, len(knots) - 1 - p))
        for i in range(len(knots) - 1 - p):
            left, right = knots[i + p] - knots[i], knots[i + p + 1] - knots[i + 1]
            if left > 0:
                nxt[:, i] += (u - knots[i]) / left * basis[:, i]
            if right > 0:
                nxt[:, i] += (knots[i + p + 1] - u) / right * basis[:, i + 1]
        basis = nxt
    return basis


STATE_GROUPS = (L.R, L.V, L.Q, L.W, slice(L.M, L.M + 1))   # the channel groups of ``points``, in order


class SplineBasis:
    """Cubic (``degree``) splines over ``horizon`` nodes with ``points`` control points per state group
    (:data:`STATE_GROUPS`: r, v, q, ω, m; module docstring)."""

    def __init__(self, horizon, points, degree=3):
        self.horizon, self.degree = int(horizon), int(degree)
        self.points = tuple(int(p) for p in points)
        if len(self.points) != len(STATE_GROUPS):
            raise ValueError(f"need control points for each of r, v, q, w, m, got {self.points}")
        for p in set(self.points):
            bspline_matrix(self.horizon, p, self.degree)   # refuses a degree, count or horizon that do not fit
        self._cache = {}

    def to_dict(self):
        return {"points": list(self.points), "degree": self.degree}

    def project(self, x):
        """``Π x`` for ``x (N, K, C)`` (torch): the nearest smooth trajectories."""
        return self._apply(x, self._operators(np.zeros((self.horizon, x.shape[-1]), dtype=bool)))

    def project_known(self, x, mask):
        """The nearest smooth trajectories through the entries ``mask`` of ``x`` (module docstring).
        ``x (N, K, C)``; ``mask (K, C)`` or ``(N, K, C)`` bool (None: none known, :meth:`project`). Known
        entries of the result equal those of ``x`` (to rounding)."""
        if mask is None:
            return self.project(x)
        if mask.dim() == 2:   # one mask for the batch (sampling): one operator per channel group
            return self._apply(x, self._operators(mask.cpu().numpy()))
        mask = torch.broadcast_to(mask.to(x.device), x.shape)
        out = x.clone()
        for group, points in zip(STATE_GROUPS, self.points):   # a mask per sample (training): per distinct column
            n, k, c = x[..., group].shape
            columns = mask[..., group].permute(0, 2, 1).reshape(n * c, k)
            flat = x[..., group].permute(0, 2, 1).reshape(n * c, k)
            smooth = torch.empty_like(flat)
            unique, inverse = torch.unique(columns.cpu(), dim=0, return_inverse=True)
            for index, nodes in enumerate(unique):
                rows = (inverse == index).to(x.device)
                operator = _known_map(self.horizon, points, self.degree, tuple(bool(b) for b in nodes))
                smooth[rows] = flat[rows] @ torch.as_tensor(operator, dtype=x.dtype, device=x.device).T
            out[..., group] = smooth.reshape(n, c, k).permute(0, 2, 1)
        return out

    def _operators(self, mask):
        """``[(channels, L (K, K))]`` for a ``(K, C)`` bool mask: the state channels grouped by control points
        and known nodes, each group with its map (cached per mask)."""
        key = mask.tobytes()
        if key not in self._cache:
            groups = {}
            for group, points in zip(STATE_GROUPS, self.points):
                for channel in range(group.start, group.stop):
                    nodes = tuple(bool(b) for b in mask[:, channel])
                    groups.setdefault((points, nodes), []).append(channel)
            self._cache[key] = [(torch.as_tensor(channels), torch.as_tensor(
                _known_map(self.horizon, points, self.degree, nodes))) for (points, nodes), channels in groups.items()]
        return self._cache[key]

    @staticmethod
    def _apply(x, operators):
        out = x.clone()
        for channels, operator in operators:
            channels = channels.to(x.device)
            out[..., channels] = torch.einsum("kj,njc->nkc", operator.to(x.device, x.dtype), x[..., channels])
        return out


@functools.lru_cache(maxsize=256)
def _known_map(horizon, points, degree, nodes):
    """``L (K, K)`` float64 with ``L x`` the nearest spline through ``x`` at ``nodes`` (a K-tuple of bools)."""
    basis = bspline_matrix(horizon, points, degree)
    known = np.flatnonzero(nodes)
    selector = np.eye(horizon)[known]                    # E (m, K)
    constraint = selector @ basis                        # E B (m, P)
    m = len(known)
    kkt = np.block([[basis.T @ basis, constraint.T], [constraint, np.zeros((m, m))]])
    inverse = np.linalg.pinv(kkt)
    g11, g12 = inverse[:points, :points], inverse[:points, points:]
    return basis @ (g11 @ basis.T + g12 @ selector)
