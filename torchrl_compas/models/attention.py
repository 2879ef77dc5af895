"""The attention core shared by the action-slot transformer and its decode engine."""

from __future__ import annotations

import torch
import torch.nn.functional as F

SHORT_MEMORY = 64
"""Memory length up to which CPU low-precision attention uses plain matmuls."""


def attention(
    q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, *, dropout_p: float = 0.0, is_causal: bool = False
) -> torch.Tensor:
    """``scaled_dot_product_attention`` on ``[B, H, L, hd]``; on CPU, bf16/fp16 run in fp32.

    PyTorch's CPU flash-attention backward is 1.5x (causal, L = 256) to 10x (cross-attention to a
    6-entry memory) slower in bf16 than in fp32 on our benchmark machine, so under CPU autocast
    the causal attention core is upcast, and attention to a short memory (``<= 64`` keys: the
    slots and the action) is two low-precision matmuls around an fp32 softmax; on GPU the
    native low-precision kernels are kept.
    """
    if q.device.type == "cpu" and (q.dtype in (torch.bfloat16, torch.float16) or torch.is_autocast_enabled("cpu")):
        if not is_causal and k.shape[-2] <= SHORT_MEMORY:
            # Cross-attention to a few memory entries: two low-precision matmuls (AMX) and an
            # fp32 softmax beat the fp32 flash kernel plus its casts (fwd + bwd 8.7 vs 10 ms).
            scores = torch.matmul(q, k.transpose(-1, -2)).float() * q.shape[-1] ** -0.5
            attn = F.dropout(scores.softmax(dim=-1), dropout_p, training=dropout_p > 0)
            return torch.matmul(attn.to(v.dtype), v).to(q.dtype)
        with torch.autocast("cpu", enabled=False):  # CPU autocast would cast SDPA back to bf16
            out = F.scaled_dot_product_attention(
                q.float(), k.float(), v.float(), dropout_p=dropout_p, is_causal=is_causal
            )
        return out.to(q.dtype)
    return F.scaled_dot_product_attention(q, k, v, dropout_p=dropout_p, is_causal=is_causal)
