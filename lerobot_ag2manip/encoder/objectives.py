"""Pre-training objectives and the shaped visual reward, all on batches of embeddings.

Shapes: z (B, K). ``similarity`` is S of the paper: negative L2 distance (``l2``, the paper's) or cosine.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F  # noqa: N812

OBJECTIVES = ("tcn", "r3m", "vip")
REWARDS = ("shaped", "similarity", "authors")


def similarity(a: torch.Tensor, b: torch.Tensor, kind: str = "l2") -> torch.Tensor:
    """S(a, b) along the last axis, broadcasting: (..., K), (..., K) -> (...)."""
    if kind == "l2":
        # sqrt of a clamped square keeps the gradient finite when a == b
        return -((a - b).pow(2).sum(-1).clamp_min(1e-12).sqrt())
    if kind == "cosine":
        return F.cosine_similarity(a, b, dim=-1)
    raise ValueError(f"similarity={kind!r}: expected 'l2' or 'cosine'")


def tcn_loss(
    z_i: torch.Tensor,
    z_j: torch.Tensor,
    z_k: torch.Tensor,
    episode: torch.Tensor,
    kind: str = "l2",
    negatives: int = 3,
    symmetric: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Time-contrastive loss (paper Eq. 2) for frames i < j < k of one episode per row.

    Negatives for row b are the j-frames of rows b+1 .. b+``negatives`` (cyclic), i.e. frames of other
    episodes; a shifted row from the same episode is masked out. ``symmetric`` adds the mirrored term with k
    as the anchor (j must also be closer to k than i is), as R3M and the authors' code do; the paper writes
    only the first. Returns (loss, alignment = fraction of rows with S(i, j) > S(i, k)).
    """
    batch = z_i.shape[0]
    shifts = [s % batch for s in range(1, negatives + 1) if s % batch]
    neg = torch.stack([torch.roll(z_j, -s, dims=0) for s in shifts], dim=1) if shifts else None  # (B, N, K)
    neg_same = (
        torch.stack([torch.roll(episode, -s) == episode for s in shifts], dim=1) if shifts else None
    )  # (B, N)

    def term(anchor: torch.Tensor, positive: torch.Tensor, farther: torch.Tensor) -> torch.Tensor:
        logits = [similarity(anchor, positive, kind)[:, None], similarity(anchor, farther, kind)[:, None]]
        if neg is not None:
            s_neg = similarity(anchor[:, None], neg, kind).masked_fill(neg_same, float("-inf"))
            logits.append(s_neg)
        logits = torch.cat(logits, dim=1)
        return -F.log_softmax(logits, dim=1)[:, 0]

    loss = term(z_i, z_j, z_k)
    if symmetric:
        loss = 0.5 * (loss + term(z_k, z_j, z_i))
    alignment = (similarity(z_i, z_j, kind) > similarity(z_i, z_k, kind)).float().mean()
    return loss.mean(), alignment


def embedding_penalty(z: torch.Tensor) -> torch.Tensor:
    """Paper Eq. 3: ||z||_1 + ||z||_2, averaged over the batch."""
    return (z.abs().sum(-1) + z.norm(dim=-1)).mean()


def vip_loss(
    z_0: torch.Tensor,
    z_t: torch.Tensor,
    z_t1: torch.Tensor,
    z_g: torch.Tensor,
    gamma: float = 0.98,
    kind: str = "l2",
) -> tuple[torch.Tensor, torch.Tensor]:
    """Value-implicit pre-training (VIP): V(o; g) = S(z_o, z_g), reward -1 until the goal.

    L = (1 - gamma) E[-V(o_0; g)] + log E[exp(-(r + gamma V(o_{t+1}; g) - V(o_t; g)))], for o_0 the start of
    a sub-clip, g its end and (o_t, o_{t+1}) consecutive frames inside it. Returns (loss, alignment =
    fraction with V(o_{t+1}) > V(o_0), i.e. later frames valued closer to the goal).
    """
    v_0, v_t, v_t1 = similarity(z_0, z_g, kind), similarity(z_t, z_g, kind), similarity(z_t1, z_g, kind)
    reward = -1.0
    inner = -(reward + gamma * v_t1 - v_t)
    log_mean_exp = torch.logsumexp(inner, dim=0) - math.log(inner.shape[0])
    loss = (1 - gamma) * (-v_0).mean() + log_mean_exp
    return loss, (v_t1 > v_0).float().mean()


def progress_fraction(
    z: torch.Tensor, z_0: torch.Tensor, z_g: torch.Tensor, kind: str = "l2"
) -> torch.Tensor:
    """x = (S(z, z_g) - beta) / |beta| with beta = S(z_0, z_g): 0 at the start, > 0 toward the goal.

    For the negative L2 similarity this is (d_0 - d) / d_0, 1 at the goal. Refuses beta = 0 (a goal that
    looks exactly like the start gives no direction to progress in)."""
    beta = check_goal_differs(z_0, z_g, kind)
    return (similarity(z, z_g, kind) - beta) / beta.abs()


def check_goal_differs(z_0: torch.Tensor, z_g: torch.Tensor, kind: str = "l2") -> torch.Tensor:
    """beta = S(z_0, z_g), or an error where it is 0: a goal whose embedding equals a start's gives progress
    (and Eq. 4) no direction and would divide by zero."""
    beta = similarity(z_0, z_g, kind)
    if torch.any(beta.abs() < 1e-5):  # S = -1e-6 for identical embeddings (the sqrt is clamped)
        raise ValueError(
            "the goal embedding equals the start embedding (beta = S(z_0, z_g) = 0): the goal image shows "
            "nothing to do from this start; use a goal image of the solved task, not of its start"
        )
    return beta


def visual_reward(
    z: torch.Tensor,
    z_0: torch.Tensor,
    z_g: torch.Tensor,
    reward: str = "shaped",
    alpha: float = 3.0,
    kind: str = "l2",
) -> torch.Tensor:
    """The reward of an observation embedding ``z`` toward the goal ``z_g`` from the start ``z_0``.

    ``shaped``: the paper's Eq. 4, R = exp((1 + alpha 1[S > beta]) (S - beta) / |beta|) - 1. The paper
    divides by beta itself, which for a negative-distance S (beta < 0) would reward moving away from the
    goal; |beta| is what the text describes. ``similarity``: S(z, z_g) (the "w/o reward shaping" ablation).
    ``authors``: the public code's transform of x = (d_0 - d) / d_0, exp(x) - 1 below zero and
    10 (exp(2x) - 1) above.
    """
    if reward == "similarity":
        return similarity(z, z_g, kind)
    x = progress_fraction(z, z_0, z_g, kind)
    if reward == "shaped":
        return torch.exp((1 + alpha * (x > 0).float()) * x) - 1
    if reward == "authors":
        return torch.where(x < 0, torch.exp(x) - 1, 10 * (torch.exp(2 * x) - 1))
    raise ValueError(f"reward={reward!r}: expected one of {REWARDS}")
