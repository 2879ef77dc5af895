"""C-SWM's transition: a GNN over the fully connected object graph predicting ``z' = z + T(z, a)``,
and the action attention of Biza et al. (2022) that binds the action to objects.

Dimensions: B batch, K objects, D embedding, A action size, F hidden width, E attention width.
"""

from __future__ import annotations

import torch
from torch import nn

from torchrl_compas.baselines.config import CSWMConfig


class ActionAttention(nn.Module):
    """Attention of one action over the objects: keys from the object embeddings, the query from
    the action, one head; also projects the action to the value each object may receive.

    Examples:
        >>> att = ActionAttention(4, 6, 8)
        >>> w, v = att(torch.randn(2, 3, 4), torch.eye(6)[:2])
        >>> tuple(w.shape), tuple(v.shape), bool(torch.allclose(w.sum(-1), torch.ones(2)))
        ((2, 3), (2, 6), True)
    """

    def __init__(self, embedding_dim: int, action_dim: int, attention_dim: int) -> None:
        super().__init__()
        self.key = nn.Linear(embedding_dim, attention_dim)
        self.query = nn.Linear(action_dim, attention_dim)
        self.value = nn.Linear(action_dim, action_dim)

    def forward(self, objects: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``objects [B, K, D]``, ``action [B, A]`` -> (weights ``[B, K]`` summing to one over K,
        projected action ``[B, A]``)."""
        keys = self.key(objects)  # [B, K, E]
        query = self.query(action)  # [B, E]
        scores = torch.einsum("bke,be->bk", keys, query) * keys.shape[-1] ** -0.5
        return scores.softmax(dim=-1), self.value(action)


class TransitionGNN(nn.Module):
    """``(z [B, K, D], per-object actions [B, K, A]) -> delta [B, K, D]``.

    Edge model on every ordered pair ``i != j``: ``MLP([z_i, z_j])``; node model:
    ``MLP([z_i, a_i, sum_j edge(i, j)])``; both ``Linear - ReLU - Linear - LayerNorm - ReLU -
    Linear`` as C-SWM. With one object there are no edges.
    """

    def __init__(self, embedding_dim: int, action_dim: int, hidden_dim: int, num_objects: int) -> None:
        super().__init__()
        d, a, f = embedding_dim, action_dim, hidden_dim
        self.num_objects = num_objects
        self.edge_mlp = nn.Sequential(
            nn.Linear(2 * d, f), nn.ReLU(), nn.Linear(f, f), nn.LayerNorm(f), nn.ReLU(), nn.Linear(f, f)
        )
        node_in = d + a + (f if num_objects > 1 else 0)
        self.node_mlp = nn.Sequential(
            nn.Linear(node_in, f), nn.ReLU(), nn.Linear(f, f), nn.LayerNorm(f), nn.ReLU(), nn.Linear(f, d)
        )
        # the edge list is data, not a parameter: built on the CPU, also when the model is built
        # on the meta device (shapes only: loading checks a config against its weights that way)
        src, dst = torch.where(~torch.eye(num_objects, dtype=torch.bool, device="cpu"))
        self.register_buffer("src", src, persistent=False)
        self.register_buffer("dst", dst, persistent=False)

    def forward(self, z: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        parts = [z, actions.to(z.dtype)]
        if self.num_objects > 1:
            b, k, _ = z.shape
            edges = self.edge_mlp(torch.cat([z[:, self.src], z[:, self.dst]], dim=-1))  # [B, K(K-1), F]
            agg = edges.view(b, k, k - 1, -1).sum(dim=2)  # pairs are grouped by source (row-major)
            parts.append(agg)
        return self.node_mlp(torch.cat(parts, dim=-1))


class CSWMTransition(nn.Module):
    """The transition of C-SWM and of its action-attention variants.

    ``forward(z, action)`` gives the predicted next embeddings ``[B, K, D]``:

    - ``"none"``: the action reaches the objects by ``cfg.action_binding`` (``copy`` or
      ``per_object``);
    - ``"soft"``: object i receives ``w_i * value(a)``;
    - ``"hard"``: the whole ``value(a)`` goes to the most attended object, the others get zero.

    :meth:`hard_assignments` gives, for hard attention in training, the next embeddings for every
    choice of the receiving object (``[B, K, K, D]``) with their weights ``[B, K]``: the loss takes
    the expected energy over that choice.

    Examples:
        >>> net = CSWMTransition(CSWMConfig.tiny(action_attention="soft"), action_dim=20)
        >>> tuple(net(torch.randn(2, 5, 2), torch.eye(20)[:2]).shape)
        (2, 5, 2)
    """

    def __init__(self, cfg: CSWMConfig, action_dim: int) -> None:
        super().__init__()
        self.cfg = cfg
        self.action_dim = action_dim
        k = cfg.num_objects
        self.mode = cfg.action_attention
        if self.mode == "none" and cfg.action_binding == "per_object":
            if action_dim % k:
                raise ValueError(
                    f"action_binding='per_object' reads the action as {k} objects x a actions, but the "
                    f"action size {action_dim} is not a multiple of num_objects={k}. Use "
                    f"action_binding='copy' or an attention variant."
                )
            node_action = action_dim // k
        else:
            node_action = action_dim
        self.attention = (
            ActionAttention(cfg.embedding_dim, action_dim, cfg.attention_dim) if self.mode != "none" else None
        )
        self.gnn = TransitionGNN(cfg.embedding_dim, node_action, cfg.hidden_dim, k)

    def attention_weights(self, z: torch.Tensor, action: torch.Tensor) -> torch.Tensor | None:
        """Weights ``[B, K]`` of the action over the objects (None without attention)."""
        if self.attention is None:
            return None
        return self.attention(z, action.to(z.dtype))[0]

    def object_actions(self, z: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The action each object receives, ``[B, K, A']`` (test-time rule for hard attention)."""
        b, k, _ = z.shape
        action = action.to(z.dtype)
        if self.mode == "none":
            if self.cfg.action_binding == "per_object":
                return action.view(b, k, -1)
            return action.unsqueeze(1).expand(b, k, -1)
        weights, value = self.attention(z, action)
        if self.mode == "soft":
            return weights.unsqueeze(-1) * value.unsqueeze(1)
        choice = torch.nn.functional.one_hot(weights.argmax(dim=-1), k).to(z.dtype)  # [B, K]
        return choice.unsqueeze(-1) * value.unsqueeze(1)

    def forward(self, z: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return z + self.gnn(z, self.object_actions(z, action))

    def hard_assignments(self, z: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Hard attention in training: next embeddings ``[B, K, K, D]`` (entry ``[:, i]``: the
        action given to object i only) and the attention weights ``[B, K]``."""
        if self.mode != "hard":
            raise ValueError(f"hard_assignments is for action_attention='hard'; this model has {self.mode!r}.")
        b, k, d = z.shape
        weights, value = self.attention(z, action.to(z.dtype))
        eye = torch.eye(k, dtype=z.dtype, device=z.device)  # [i, object]
        acts = eye.view(1, k, k, 1) * value.view(b, 1, 1, -1)  # [B, i, K, A]
        zz = z.unsqueeze(1).expand(b, k, k, d)
        nxt = zz + self.gnn(zz.reshape(b * k, k, d), acts.reshape(b * k, k, -1)).view(b, k, k, d)
        return nxt, weights
