"""TensorDict wrapper of the action-slot transformer."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from torchrl_compas import keys as K
from torchrl_compas._checks import check_action, check_tokens, fold, get_key, unfold
from torchrl_compas.models.transformer import ActionSlotTransformer


class ActionSlotTransformerModule(TensorDictModuleBase):
    """Token logits of a frame from slots and an action (teacher forcing), and generation.

    ``forward`` reads ``slots [*, K, D]``, ``action [*, A]`` and the target ``tokens int64 [*, N]``
    and writes ``token_logits [*, N, V]``; logits at ``i`` see only ``tokens[..., :i]``.
    :meth:`generate` decodes the tokens of the next frame with the key/value cache.

    Args:
        transformer: the network.
        slots_key: the slots ``forward`` reads.
        action_key: the action ``forward`` reads.
        tokens_key: the tokens ``forward`` reads.
        logits_key: the token logits ``forward`` writes.
        one_hot_actions: actions must be one-hot rows (a model built for a ``OneHot`` spec).
    """

    def __init__(
        self,
        transformer: ActionSlotTransformer,
        *,
        slots_key: NestedKey = K.SLOTS,
        action_key: NestedKey = K.ACTION,
        tokens_key: NestedKey = K.TOKENS,
        logits_key: NestedKey = K.TOKEN_LOGITS,
        one_hot_actions: bool = False,
    ) -> None:
        super().__init__()
        self.transformer = transformer
        self.one_hot_actions = one_hot_actions
        self.slots_key = slots_key
        self.action_key = action_key
        self.tokens_key = tokens_key
        self.logits_key = logits_key
        self.in_keys = [slots_key, action_key, tokens_key]
        self.out_keys = [logits_key]

    def _memory(self, slots: torch.Tensor, action: torch.Tensor | None) -> tuple[torch.Tensor, torch.Size]:
        flat, lead = fold(slots, 2)
        if action is not None:
            action = fold(check_action(action, self.transformer.action_dim, lead, one_hot=self.one_hot_actions), 1)[0]
        return self.transformer.memory(flat, action), lead

    def logits(self, slots: torch.Tensor, action: torch.Tensor | None, tokens: torch.Tensor) -> torch.Tensor:
        """Teacher-forced logits ``[*, N, V]``.

        Args:
            slots: ``[*, K, D]``.
            action: ``[*, A]``, or None for the learned no-op token.
            tokens: ``int64 [*, N]`` targets.
        """
        memory, lead = self._memory(slots, action)
        tokens = check_tokens(tokens, self.transformer.num_tokens, self.transformer.vocab_size)
        return unfold(self.transformer(memory, tokens.reshape(memory.shape[0], -1)), lead)

    def paired_logits(
        self,
        slots: torch.Tensor,
        action: torch.Tensor,
        tokens: torch.Tensor,
        next_tokens: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Both COMPAS branches in one batched pass.

        Args:
            slots: ``[*, K, D]`` slots of frame t.
            action: ``[*, A]`` action a_t.
            tokens: ``int64 [*, N]`` tokens of frame t (no-op branch, L_t).
            next_tokens: ``int64 [*, N]`` tokens of frame t+1 (action branch, L_t+1).

        Returns:
            ``(logits_t, logits_next)``, each ``[*, N, V]``.
        """
        net = self.transformer
        flat, lead = fold(slots, 2)
        action = fold(check_action(action, net.action_dim, lead, one_hot=self.one_hot_actions), 1)[0]
        memory = torch.cat([net.memory(flat, None), net.memory(flat, action)], dim=0)
        targets = torch.cat(
            [
                check_tokens(tokens, net.num_tokens, net.vocab_size, "tokens").reshape(-1, net.num_tokens),
                check_tokens(next_tokens, net.num_tokens, net.vocab_size, "next tokens").reshape(-1, net.num_tokens),
            ]
        )
        logits_t, logits_next = net(memory, targets).chunk(2, dim=0)
        return unfold(logits_t, lead), unfold(logits_next, lead)

    def generate(
        self,
        slots: torch.Tensor,
        action: torch.Tensor | None,
        *,
        greedy: bool = True,
        temperature: float = 1.0,
        generator: torch.Generator | None = None,
        use_cache: bool = True,
        compile: bool = False,
    ) -> torch.Tensor:
        """Tokens ``int64 [*, N]`` of the frame after ``action [*, A]`` from ``slots [*, K, D]``.

        With ``action=None`` the no-op token is used (reconstruction of the current frame).
        See :meth:`ActionSlotTransformer.generate` for the other arguments.
        """
        memory, lead = self._memory(slots, action)
        tokens = self.transformer.generate(
            memory,
            greedy=greedy,
            temperature=temperature,
            generator=generator,
            use_cache=use_cache,
            compile=compile,
        )
        return unfold(tokens, lead)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        slots = get_key(tensordict, self.slots_key, "slots [*, K, D]")
        action = get_key(tensordict, self.action_key, "action [*, A]")
        tokens = get_key(tensordict, self.tokens_key, "target tokens [*, N]")
        tensordict.set(self.logits_key, self.logits(slots, action, tokens))
        return tensordict
