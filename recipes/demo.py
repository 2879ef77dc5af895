"""A one-minute tour of torchrl_compas on CPU: build the paper Pong model, take one optimiser step
on random frames, and predict the next frame's tokens and slots.

    python recipes/demo.py                  # paper Pong preset, batch 8
    python recipes/demo.py --preset tiny    # seconds

A smoke test of the install, not a training run (that is ``recipes/train.py``, the README's main
job). Frames are random uint8 images of the right shape; nothing is downloaded.
"""

from __future__ import annotations

import argparse
import time

import torch
from tensordict import TensorDict
from torchrl.data import OneHot

from torchrl_compas import COMPASConfig, COMPASLoss, make_compas_world_model

PRESETS = {"paper_pong": COMPASConfig.paper_pong, "tiny": COMPASConfig.tiny}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", choices=sorted(PRESETS), default="paper_pong")
    parser.add_argument("--batch", type=int, default=8, help="transitions per batch")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    # Seeding: one block, everything below draws from it.
    torch.manual_seed(args.seed)

    cfg = PRESETS[args.preset]()
    action_spec = OneHot(6)  # Pong's six actions, one-hot
    world_model = make_compas_world_model(cfg, action_spec)
    loss_fn = COMPASLoss(world_model)
    n_params = sum(p.numel() for p in world_model.parameters())
    print(
        f"COMPAS {args.preset}: {n_params / 1e6:.2f}M parameters, {cfg.num_tokens} tokens/frame, "
        f"{cfg.slots.num_slots} slots"
    )

    # Two parameter groups as in the paper: the dVAE at 3e-4, the rest at 1e-4.
    dvae_params = list(world_model.tokenizer.parameters())
    dvae_ids = {id(p) for p in dvae_params}
    rest = [p for p in world_model.parameters() if id(p) not in dvae_ids]
    optim = torch.optim.Adam([{"params": dvae_params, "lr": 3e-4}, {"params": rest, "lr": 1e-4}])

    s, b = cfg.tokenizer.image_size, args.batch
    batch = TensorDict(
        {
            "pixels": torch.randint(0, 256, (b, 3, s, s), dtype=torch.uint8),
            "action": action_spec.rand((b,)).float(),
            ("next", "pixels"): torch.randint(0, 256, (b, 3, s, s), dtype=torch.uint8),
        },
        batch_size=[b],
    )

    t0 = time.perf_counter()
    losses = loss_fn(batch)
    total = sum(v for k, v in losses.items() if k.startswith("loss_"))
    optim.zero_grad()
    total.backward()
    optim.step()
    t_train = time.perf_counter() - t0
    print(f"one optimiser step on {b} transitions in {t_train:.2f}s")
    for key in ("loss_reconstruction", "loss_current_tokens", "loss_next_tokens"):
        print(f"  {key:<22} {losses[key].item():.4f}")
    print(f"  {'total':<22} {total.item():.4f}  (= L_rec + 0.2 L_t + 0.8 L_t+1)")

    # One step ahead: encode frame t, generate frame t+1's tokens with the KV cache, re-encode.
    world_model.eval()
    t0 = time.perf_counter()
    with torch.no_grad():
        td = world_model.encode(batch.select("pixels", "action"))
        world_model(td)
    t_pred = time.perf_counter() - t0
    print(f"predicted one step ahead for {b} frames in {t_pred:.2f}s ({b / t_pred:.1f} frames/s):")
    print(
        f"  next tokens {list(td['next', 'tokens'].shape)}, next slots {list(td['next', 'slots'].shape)}, "
        f"reward {list(td['next', 'reward'].shape)}"
    )
    pixels = world_model.decode(td["next", "tokens"])
    print(f"  decoded next frames {list(pixels.shape)} in [{pixels.min():.2f}, {pixels.max():.2f}]")


if __name__ == "__main__":
    main()
