"""WR-InfoNCE (paper Eq. 14, DESIGN Sec. 6) and the baselines' losses.

Every loss takes, for a batch of B windows of K samples (sample 0 = T0, 1.. = perturbations):
``scores`` [B, K] (the metric's s_j) and the per-sample errors; it returns the mean over
windows of the window loss.

Normalized error n(e) = e * 128 / S takes e in **millimetres** (S in px). The paper's weight
curve ramps on x = n(e_j) - n(e_i) over [0, x_limit = 0.75] (w(0) ~ 0, w(0.5) = 0.19,
w(0.75) ~ 1), so the unit decides which pairs count as ambiguous. At the D415's 1280 x 720
(fx ~ 910 px) and bin distances of 0.5-0.9 m, 1 mm of surface displacement is 1-1.8 image px,
so with e in mm n(e) is about the error in pixels of the 128 x 128 network input and the ramp
down-weights pairs less than about a network pixel apart. Measured on zigzag-bracket windows
(S = 92, ``stats.py``), over ordered pairs: in mm 3 % get w < 0.01, 11 % lie on the ramp, 86 %
get w = 1; in cm 24 % / 53 % / 23 % (pairs several pixels apart would count as ambiguous); in
metres every weight is ~4e-5 and the loss collapses to its positive's own term.
"""

from __future__ import annotations

import torch

#: InfoNCE temperature (paper: 0.1).
TAU = 0.1
#: Above this x the weight is 1 (paper: 0.75).
X_LIMIT = 0.75
#: w(x) = X2 * exp(X1 * (x - X0)) - X3 on [0, X_LIMIT] (paper: 0.5, 7, 0.2, 0.006).
X0, X1, X2, X3 = 0.5, 7.0, 0.2, 0.006
#: Unit of e in n(e): millimetres (see the module docs).
E_UNIT_M = 1e-3
#: Side of the network input, px (n(e) = e * 128 / S).
NETWORK_PX = 128
#: Triplet baseline: positive when ADD-S to T0 < this fraction of the diameter (paper: 0.1 d).
TRIPLET_POSITIVE_FRACTION = 0.1
#: Triplet margin, in score units (scores lie in [-1, 1]).
TRIPLET_MARGIN = 0.1


def normalized_error(e_m: torch.Tensor, window_px: int) -> torch.Tensor:
    """n(e) = e[mm] * 128 / S."""
    return e_m / E_UNIT_M * (NETWORK_PX / window_px)


def weight(x: torch.Tensor) -> torch.Tensor:
    """w(x): 0 for x < 0, 1 for x > x_limit, x2 exp(x1 (x - x0)) - x3 in between."""
    ramp = X2 * torch.exp(X1 * (x - X0)) - X3
    return torch.where(x < 0, torch.zeros_like(x), torch.where(x > X_LIMIT, torch.ones_like(x), ramp))


def _anchor_terms(scores: torch.Tensor, log_w: torch.Tensor, tau: float) -> torch.Tensor:
    """-log(exp(s_i/tau) / sum_j exp(log w_ij) exp(s_j/tau)) for every anchor i -> [B, K]."""
    logits = scores / tau
    log_den = torch.logsumexp(logits[:, None, :] + log_w, dim=2)
    return log_den - logits


def wr_infonce(scores: torch.Tensor, n: torch.Tensor, tau: float = TAU) -> torch.Tensor:
    """WR-InfoNCE as DESIGN Sec. 6 reads Eq. 14: for each anchor i,
    L_i = -log( exp(s_i/tau) / (exp(s_i/tau) + sum_{j != i} w(n_j - n_i) exp(s_j/tau)) ):
    the positive's own term has weight 1 (as in InfoNCE, so L_i >= 0), and anchors with no
    worse sample (no j with n_j > n_i) are skipped. Window loss = sum over anchors; the batch
    loss is the mean over windows."""
    x = n[:, None, :] - n[:, :, None]  # x[b, i, j] = n_j - n_i
    w = weight(x)
    eye = torch.eye(n.shape[1], dtype=torch.bool, device=n.device)
    w = torch.where(eye, torch.ones_like(w), w)
    terms = _anchor_terms(scores, torch.log(w), tau)
    valid = (x > 0).any(dim=2)
    return (terms * valid).sum(dim=1).mean()


def ranking_infonce(scores: torch.Tensor, n: torch.Tensor, tau: float = TAU) -> torch.Tensor:
    """Ranking InfoNCE (RINCE-in, Hoffmann et al. AAAI'22; reference/algorithms.md Sec. 3) with
    the window Chamfer error as the ranking: the samples are ranked by n(e), samples of equal
    error form one rank P_r, and
    l_r = -log( sum_{p in P_r} exp(s_p/tau) / sum_{k: n_k >= n_r} exp(s_k/tau) ),
    every worse sample weighted 1 (what WR-InfoNCE changes). Ranks with no worse sample are
    skipped; window loss = sum over ranks (as WR-InfoNCE sums anchors)."""
    same = n[:, :, None] == n[:, None, :]
    not_better = n[:, None, :] >= n[:, :, None]
    logits = scores / tau
    neg_inf = torch.tensor(float("-inf"), dtype=scores.dtype, device=scores.device)
    log_num = torch.logsumexp(torch.where(same, logits[:, None, :], neg_inf), dim=2)
    log_den = torch.logsumexp(torch.where(not_better, logits[:, None, :], neg_inf), dim=2)
    # Each rank once: its members share l_r, so weight each by 1 / |P_r|.
    per_anchor = (log_den - log_num) / same.sum(dim=2)
    valid = (n[:, None, :] > n[:, :, None]).any(dim=2)
    return (per_anchor * valid).sum(dim=1).mean()


def triplet(scores: torch.Tensor, adds_m: torch.Tensor, diameter_m: float, margin: float = TRIPLET_MARGIN) -> torch.Tensor:
    """Pose-conditioned triplet loss (FoundationPose; paper Sec. IV: positive = ADD-S to T0
    below 0.1 d, T0 itself included): mean over (positive, negative) pairs of a window of
    max(0, s_neg - s_pos + margin); windows without negatives contribute 0."""
    pos = adds_m < TRIPLET_POSITIVE_FRACTION * diameter_m
    pair = pos[:, :, None] & ~pos[:, None, :]  # [b, p, q]: p positive, q negative
    hinge = torch.relu(scores[:, None, :] - scores[:, :, None] + margin)
    count = pair.sum(dim=(1, 2)).clamp(min=1)
    return ((hinge * pair).sum(dim=(1, 2)) / count).mean()


LOSSES = ("wr", "rince", "triplet")
