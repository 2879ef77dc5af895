"""Slot attention (Locatello et al., 2020) over dVAE tokens.

Dimensions: B batch, N inputs (tokens), E input width, K slots, D slot width, V vocabulary.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from torchrl_compas.config import APPEARANCE_MOMENTUM, APPEARANCE_SCALE, HUE_WEIGHTS, SlotEncoderConfig
from torchrl_compas.models.slot_decoder import SlotMixtureDecoder


class SlotAttention(nn.Module):
    """Iterative slot attention with a learned diagonal Gaussian initialisation.

    Attention is a softmax over slots (slots compete for inputs), renormalised over inputs into a
    weighted mean; slots are updated by a GRU and a residual MLP. Only the last iteration carries
    gradient (the first ``iterations - 1`` run without a graph, Chang et al. 2022), which keeps
    the backward pass as cheap as one iteration and stabilises training; a straight-through term
    lets the learned initialisation still receive gradient.

    The output is invariant to a permutation of the inputs, and equivariant to a permutation of the
    initial slots.

    With ``init="farthest"`` (not in the paper) the slots start from the data and take their
    inputs by what the inputs are, not by a learned query: slot ``k`` starts at the value of the
    ``k``-th input picked by farthest-point sampling in key space (the first is the input farthest
    from the mean key, each next one the farthest from all picked so far), and each iteration is a
    step of soft k-means on the keys (a token's logit for a slot is minus half its squared
    distance to the slot's key centroid, times ``D ** -0.5``; the centroid moves to the
    attention-weighted mean of the keys) while the GRU and MLP update the slot's content from the
    values as in the paper. Every distinct kind of input (a distinct key) then has a slot of its
    own as long as there are at most ``K`` kinds; the spare slots repeat the commonest. The encoding is
    deterministic (no random draw), and invariant to a permutation of the inputs up to ties
    between equally far inputs.

    Args:
        input_dim: input width ``E``.
        slot_dim: slot width ``D``.
        num_slots: number of slots ``K``.
        iterations: number of attention iterations.
        mlp_hidden: hidden width of the residual update MLP.
        epsilon: added to the attention before renormalising over inputs.
        init: ``"gaussian"`` (slots drawn from ``N(mu, diag(sigma^2))``), ``"learned"`` (K
            learned starting slots, deterministic) or ``"farthest"`` (slots start at K inputs
            far apart in key space and group inputs by their keys: soft k-means, see above).
        attention_grad: let the loss's gradient reach the attention weights (the paper). False:
            the weights are detached, so training shapes what a slot says about its inputs but
            never which inputs it takes.
    """

    def __init__(
        self,
        input_dim: int,
        slot_dim: int,
        num_slots: int,
        iterations: int = 5,
        mlp_hidden: int = 128,
        epsilon: float = 1e-8,
        init: str = "gaussian",
        attention_grad: bool = True,
    ) -> None:
        super().__init__()
        self.init = init
        self.attention_grad = attention_grad
        self.num_slots = num_slots
        self.slot_dim = slot_dim
        self.iterations = iterations
        self.epsilon = epsilon
        self.scale = slot_dim**-0.5
        self.slots_mu = nn.Parameter(torch.zeros(1, 1, slot_dim))
        self.slots_log_sigma = nn.Parameter(torch.zeros(1, 1, slot_dim))
        nn.init.xavier_uniform_(self.slots_mu)
        nn.init.xavier_uniform_(self.slots_log_sigma)
        if init == "learned":
            self.slots_init = nn.Parameter(torch.empty(1, num_slots, slot_dim))
            nn.init.xavier_uniform_(self.slots_init)
        self.norm_inputs = nn.LayerNorm(input_dim)
        self.to_k = nn.Linear(input_dim, slot_dim, bias=False)
        self.to_v = nn.Linear(input_dim, slot_dim, bias=False)
        self.norm_slots = nn.LayerNorm(slot_dim)
        self.to_q = nn.Linear(slot_dim, slot_dim, bias=False)
        self.gru = nn.GRUCell(slot_dim, slot_dim)
        self.norm_mlp = nn.LayerNorm(slot_dim)
        self.mlp = nn.Sequential(nn.Linear(slot_dim, mlp_hidden), nn.ReLU(), nn.Linear(mlp_hidden, slot_dim))

    @property
    def takes_initial_slots(self) -> bool:
        """Whether :meth:`forward` can start from given slots (e.g. the previous frame's): not
        with ``init="farthest"``, which starts from the inputs."""
        return self.init != "farthest"

    def initial_slots(
        self,
        batch: int,
        generator: torch.Generator | int | None = None,
        *,
        device=None,
        dtype=None,
        shared: bool = False,
    ) -> torch.Tensor:
        """Draw ``[B, K, D]`` initial slots from ``N(mu, diag(sigma^2))``.

        Args:
            batch: ``B``.
            generator: makes the draw reproducible when given: a ``torch.Generator`` on ``device``,
                or an int seed.
            shared: one draw for the whole batch (then an encoding depends on its own input only,
                not on its row in the batch: what evaluation wants).
        """
        device = device or self.slots_mu.device
        dtype = dtype or self.slots_mu.dtype
        if self.init == "learned":
            return self.slots_init.expand(batch, -1, -1).to(dtype)
        if self.init == "farthest":
            raise ValueError(
                "SlotAttention(init='farthest') starts its slots from the inputs, so it has no initial "
                "slots without them; call it on the inputs (forward), or build it with init='gaussian'."
            )
        if isinstance(generator, int) and not isinstance(generator, bool):
            generator = torch.Generator(device=device).manual_seed(generator)
        rows = 1 if shared else batch
        noise = torch.randn(
            rows, self.num_slots, self.slot_dim, generator=generator, device=device, dtype=dtype
        ).expand(batch, -1, -1)
        return self.slots_mu + self.slots_log_sigma.exp() * noise

    def step(
        self, slots: torch.Tensor, k: torch.Tensor, v: torch.Tensor, centroids: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, ...]:
        """One iteration.

        Args:
            slots: ``[B, K, D]``.
            k: ``[B, N, D]`` keys of the inputs.
            v: ``[B, N, D]`` values of the inputs.
            centroids: ``[B, K, D]`` the slots' key centroids (``init="farthest"``); when given,
                a token's logit for a slot is ``-|k - centroid|^2 / 2`` times the scale instead
                of the query-key product, and the step returns the new centroids too.

        Returns:
            new slots ``[B, K, D]`` and attention ``[B, K, N]`` (softmax over slots), then the
            new centroids ``[B, K, D]`` when ``centroids`` was given.
        """
        b, k_slots, d = slots.shape
        if centroids is None:
            q = self.to_q(self.norm_slots(slots)) * self.scale  # [B, K, D]
            logits = torch.bmm(q, k.transpose(1, 2))  # [B, K, N]
        else:  # -|c - k|^2 / 2 up to the |k|^2 term, which is the same for every slot
            logits = (
                torch.bmm(centroids, k.transpose(1, 2)) - 0.5 * centroids.pow(2).sum(-1, keepdim=True)
            ) * self.scale
        attn = logits.softmax(dim=1)  # compete over slots
        if not self.attention_grad:
            attn = attn.detach()
        weights = attn + self.epsilon
        weights = weights / weights.sum(dim=-1, keepdim=True)  # weighted mean over inputs
        updates = torch.bmm(weights, v)  # [B, K, D]
        slots = self.gru(updates.reshape(-1, d), slots.reshape(-1, d)).reshape(b, k_slots, d)
        slots = slots + self.mlp(self.norm_mlp(slots))
        if centroids is not None:
            return slots, attn, torch.bmm(weights.detach(), k.detach())
        return slots, attn

    def forward(
        self,
        inputs: torch.Tensor,
        generator: torch.Generator | int | None = None,
        slots: torch.Tensor | None = None,
        key_inputs: torch.Tensor | None = None,
        keys: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Group ``inputs`` into slots.

        Args:
            inputs: ``[B, N, E]``.
            generator: a generator or an int seed for the initial slots (ignored when ``slots``
                is given).
            slots: optional initial slots ``[B, K, D]`` (e.g. the previous frame's slots).
            key_inputs: optional ``[B, N, E]`` the keys are computed from (default: ``inputs``,
                from which the values always are).
            keys: optional ``[B, N, D]`` keys as they are (no projection; e.g. fixed codes).

        Returns:
            slots ``[B, K, D]`` and attention ``[B, K, N]`` of the last iteration.
        """
        normed = self.norm_inputs(inputs)
        v = self.to_v(normed)
        if keys is not None:
            k = keys.to(v.dtype)
        else:  # one LayerNorm for keys and values unless asked otherwise: the paper's graph, bit for bit
            k = self.to_k(normed if key_inputs is None else self.norm_inputs(key_inputs))
        if self.init == "farthest":
            if slots is not None:
                raise ValueError(
                    "SlotAttention(init='farthest') starts from its inputs and cannot take initial slots "
                    "(e.g. the previous frame's, as model.dynamics='slots' does); use init='gaussian' there."
                )
            return self._farthest(k, v)
        if slots is None:
            slots = self.initial_slots(inputs.shape[0], generator, device=inputs.device, dtype=inputs.dtype)
        init = slots
        with torch.no_grad():
            for _ in range(self.iterations - 1):
                slots, _ = self.step(slots, k, v)
        # Straight-through to the initialisation (Jia et al., 2023): the value is the detached
        # fixed-point iterate, the gradient also reaches mu and sigma as if the iterations were
        # the identity.
        slots = slots.detach() + init - init.detach()
        return self.step(slots, k, v)

    def _farthest(self, k: torch.Tensor, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``init="farthest"``: seeds by farthest-point sampling of the keys ``[B, N, D]``, then
        soft k-means on the keys while the slots' content updates from the values ``[B, N, D]``."""
        n = k.shape[1]
        if self.num_slots > n:
            raise ValueError(
                f"SlotAttention(init='farthest') picks its {self.num_slots} slots among the {n} inputs; "
                f"use at most {n} slots, or init='gaussian'."
            )
        seeds = farthest_points(k.detach(), self.num_slots)  # [B, K]
        index = seeds.unsqueeze(-1)
        centroids = k.detach().gather(1, index.expand(-1, -1, k.shape[-1]))  # [B, K, D_k]
        slots = v.gather(1, index.expand(-1, -1, v.shape[-1]))  # [B, K, D]: a slot starts as what its seed says
        with torch.no_grad():
            s = slots.detach()
            for _ in range(self.iterations - 1):
                s, _, centroids = self.step(s, k, v, centroids)
        slots = s + slots - slots.detach()  # the seeds' values get gradient as in the straight-through above
        slots, attn, _ = self.step(slots, k, v, centroids)
        return slots, attn


def farthest_points(points: torch.Tensor, num: int) -> torch.Tensor:
    """Farthest-point sampling: ``num`` indices into ``points [B, N, D]`` per row, ``[B, num]``.

    The first is the point farthest from the row's mean, each next one the point farthest from all
    picked so far (ties go to the lowest index). Among ``M >= num`` distinct points every pick is a
    different one; with fewer, the picks after the ``M``-th repeat the point nearest the mean (the
    most common kind, such as a background).

    Examples:
        >>> pts = torch.tensor([[[0.0], [0.0], [5.0], [0.0], [-3.0]]])
        >>> farthest_points(pts, 3).tolist(), farthest_points(pts, 4).tolist()
        ([[2, 4, 0]], [[2, 4, 0, 0]])
    """
    to_mean = (points - points.mean(1, keepdim=True)).pow(2).sum(-1)  # [B, N]
    typical = to_mean.argmin(dim=1)  # [B]
    tol = 1e-6 * to_mean.amax(dim=1)  # [B]: nearer than this counts as the same point
    score = to_mean
    nearest = torch.full_like(to_mean, float("inf"))
    picks = []
    for _ in range(num):
        best, far = score.max(dim=1)
        i = torch.where(best > tol, far, typical)  # [B]
        picks.append(i)
        chosen = points.gather(1, i.view(-1, 1, 1).expand(-1, 1, points.shape[-1]))  # [B, 1, D]
        nearest = torch.minimum(nearest, (points - chosen).pow(2).sum(-1))
        score = nearest
    return torch.stack(picks, dim=1)


def hue(patches: torch.Tensor, channels: int = 3) -> torch.Tensor:
    """Patches ``[..., C * p * p]`` (channel-major, values in ``[0, 1]``) seen by hue (same
    shape): a pixel ``rgb`` with brightness ``l`` (its channels' mean) has the colour
    ``(rgb - l) / (l + c)``; each pixel becomes ``a l + b h``, with ``h`` the colour of the
    patch's most colourful pixel and ``(a, b, c) =`` :data:`~torchrl_compas.config.HUE_WEIGHTS`.

    Examples:
        >>> flat = lambda rgb: torch.tensor(rgb).view(3, 1).expand(3, 4).reshape(12)  # a 2x2 patch
        >>> grey, light_grey = flat([0.2, 0.2, 0.2]), flat([0.6, 0.6, 0.6])
        >>> float((hue(grey) - hue(light_grey)).norm()) < 0.2  # shades of grey fall together
        True
        >>> red, dark_red = flat([0.9, 0.1, 0.1]), flat([0.45, 0.05, 0.05])
        >>> float((hue(red) - hue(dark_red)).norm()) < float((hue(red) - hue(grey)).norm()) / 4
        True
        >>> edge = flat([0.2, 0.2, 0.2]).view(3, 4); edge[:, 0] = torch.tensor([0.9, 0.1, 0.1])
        >>> bool((hue(edge.reshape(12)) - hue(red)).norm() < (hue(edge.reshape(12)) - hue(grey)).norm())
        True
    """
    a, b, c = HUE_WEIGHTS
    pixels = patches.unflatten(-1, (channels, -1))  # [..., C, P]
    light = pixels.mean(-2, keepdim=True)  # [..., 1, P]
    colour = (pixels - light) / (light + c)  # [..., C, P]
    most = colour.norm(dim=-2, keepdim=True).argmax(-1, keepdim=True)  # [..., 1, 1]
    h = colour.gather(-1, most.expand(*colour.shape[:-1], 1))  # [..., C, 1]
    return (a * light + b * h).flatten(-2)


class SlotEncoder(nn.Module):
    """Tokens to slots: token embedding + learned positions, LayerNorm + MLP, slot attention.

    With ``cfg.mixture_decoder`` it also holds :attr:`mixture_decoder` (a
    :class:`~torchrl_compas.models.slot_decoder.SlotMixtureDecoder`), which
    ``COMPASLoss(slot_decoder_coef=...)`` trains; encoding does not use it.

    Args:
        cfg: the slot encoder configuration.
        vocab_size: ``V``.
        num_tokens: ``N`` (a square grid).
        patch_dim: ``C * p * p``, the width of a token's pixel patch: needed with
            ``cfg.appearance_keys``, whose keys :meth:`observe` learns from the data.

    Examples:
        >>> enc = SlotEncoder(SlotEncoderConfig(num_slots=3, slot_dim=16, embed_dim=16), 32, 16)
        >>> slots, attn = enc(torch.randint(0, 32, (2, 16)))
        >>> tuple(slots.shape), tuple(attn.shape)
        ((2, 3, 16), (2, 3, 16))
    """

    def __init__(self, cfg: SlotEncoderConfig, vocab_size: int, num_tokens: int, patch_dim: int | None = None) -> None:
        super().__init__()
        self.cfg = cfg
        self.vocab_size = vocab_size
        self.num_tokens = num_tokens
        e = cfg.embed_dim
        self.token_embedding = nn.Embedding(vocab_size, e)
        self.position_embedding = nn.Parameter(torch.zeros(1, num_tokens, e))
        nn.init.trunc_normal_(
            self.position_embedding, std=cfg.position_std, a=-2 * cfg.position_std, b=2 * cfg.position_std
        )
        self.mlp = nn.Sequential(nn.LayerNorm(e), nn.Linear(e, cfg.mlp_hidden), nn.ReLU(), nn.Linear(cfg.mlp_hidden, e))
        self.slot_attention = SlotAttention(
            e, cfg.slot_dim, cfg.num_slots, cfg.iterations, cfg.mlp_hidden, cfg.epsilon, cfg.init, cfg.attention_grad
        )
        if cfg.appearance_keys:  # running means of each token's patches (observe), saved with the weights
            if not (isinstance(patch_dim, int) and patch_dim > 0):
                raise ValueError(
                    "SlotEncoder with cfg.appearance_keys needs patch_dim = C * p * p, the width of a "
                    f"token's pixel patch (48 for RGB 4x4 patches); got patch_dim={patch_dim!r}."
                )
            g = math.isqrt(num_tokens)
            if g * g != num_tokens:
                raise ValueError(f"appearance keys need a square token grid; got num_tokens={num_tokens}.")
            rows, cols = torch.meshgrid(torch.arange(g), torch.arange(g), indexing="ij")
            coordinates = torch.stack([rows, cols], -1).reshape(num_tokens, 2).float() / max(g - 1, 1)
            self.register_buffer("key_codes", torch.zeros(vocab_size, patch_dim))  # [V, P], in [0, 1]
            self.register_buffer("key_seen", torch.zeros(vocab_size, dtype=torch.bool))  # [V]
            self.register_buffer("key_coordinates", coordinates)  # [N, 2] in [0, 1]
        elif cfg.fixed_keys:  # drawn from the model's seed, saved with the weights, never trained
            self.register_buffer("key_codes", torch.randn(vocab_size, cfg.slot_dim))
            self.register_buffer("key_position_codes", torch.randn(num_tokens, cfg.slot_dim))
        self.mixture_decoder = (
            SlotMixtureDecoder(cfg.slot_dim, num_tokens, vocab_size, cfg.mlp_hidden, cfg.mixture_positions)
            if cfg.mixture_decoder
            else None
        )

    @torch.no_grad()
    def observe(self, tokens: torch.Tensor, patches: torch.Tensor) -> None:
        """Update the appearance keys (``cfg.appearance_keys``) from one batch: each token id's
        key moves to the mean of its patches by :data:`APPEARANCE_MOMENTUM` (set outright the
        first time it is seen).

        Args:
            tokens: ``int64 [B, N]``.
            patches: ``[B, N, P]`` the pixel patch of each token, values in ``[0, 1]``.
        """
        if not self.cfg.appearance_keys:
            raise ValueError("observe learns appearance keys; build the encoder with cfg.appearance_keys=True.")
        v, p = self.key_codes.shape
        if patches.shape != (*tokens.shape, p):
            raise ValueError(f"patches must be [B, N, {p}] for tokens {list(tokens.shape)}; got {list(patches.shape)}.")
        ids = tokens.reshape(-1)
        sums = torch.zeros(v, p, device=ids.device).index_add_(0, ids, patches.reshape(-1, p).float())
        counts = torch.bincount(ids, minlength=v)
        here = counts > 0
        means = sums[here] / counts[here].unsqueeze(1)
        rate = torch.where(self.key_seen[here], APPEARANCE_MOMENTUM, 1.0).unsqueeze(1)
        self.key_codes[here] += rate * (means - self.key_codes[here])
        self.key_seen |= here

    def keys(self, tokens: torch.Tensor) -> torch.Tensor | None:
        """Fixed keys of ``tokens [B, N]`` (``[B, N, D]``, or ``[B, N, C * p * p (+ 2)]`` with
        appearance keys); None when the keys are learned."""
        w = self.cfg.key_position
        if self.cfg.appearance_keys:
            codes = hue(self.key_codes) if self.cfg.appearance_hue else self.key_codes  # [V, C * p * p]
            keys = APPEARANCE_SCALE * codes[tokens]  # [B, N, C * p * p]
            if w > 0:
                where = (APPEARANCE_SCALE * w) * self.key_coordinates.expand(tokens.shape[0], -1, -1)
                keys = torch.cat([keys, where], dim=-1)
            return keys
        if self.cfg.fixed_keys:
            return self.key_codes[tokens] + w * self.key_position_codes  # [B, N, D]
        return None

    def embed(self, tokens: torch.Tensor, position_weight: float = 1.0) -> torch.Tensor:
        """``[B, N]`` token indices to slot-attention inputs ``[B, N, E]``, the position
        embedding at ``position_weight``."""
        x = self.token_embedding(tokens) + position_weight * self.position_embedding
        return self.mlp(x)

    def forward(
        self,
        tokens: torch.Tensor,
        generator: torch.Generator | int | None = None,
        slots: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Encode token indices.

        Args:
            tokens: ``int64 [B, N]``.
            generator: a generator or an int seed for the initial slots.
            slots: optional initial slots ``[B, K, D]``.

        Returns:
            slots ``[B, K, D]`` and attention masks ``[B, K, N]``.
        """
        keys = self.keys(tokens)
        if keys is not None:
            return self.slot_attention(self.embed(tokens), generator=generator, slots=slots, keys=keys)
        w = self.cfg.key_position
        key_inputs = None if w == 1 else self.embed(tokens, w)
        return self.slot_attention(self.embed(tokens), generator=generator, slots=slots, key_inputs=key_inputs)
