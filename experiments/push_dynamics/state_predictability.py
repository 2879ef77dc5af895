"""How predictable is one step's change of the Push reward from the true state? An MLP reads the
fingertip positions at t and t-1, the cube pose at t and the action at t, and predicts the change
of minus the cube-to-goal distance over the step. Fitted on a train split, measured (R^2 and
correlation) on an eval split: an upper reference for what a world model can learn of the
actions' effect from that much data, with no vision in the way.

    python experiments/push_dynamics/state_predictability.py TRAIN EVAL [--steps 6000] > OUT.json

Outputs (JSON on stdout): ``results/trifinger-push-dynamics/state-predictability-*.json``.
"""

from __future__ import annotations

import argparse
import json
import time

import torch
from torch import nn

from torchrl_compas.data import load_dataset


def features(path: str) -> tuple[torch.Tensor, torch.Tensor]:
    """``x [N, 34]`` (fingertips at t and t-1, cube pose at t, action at t) and ``y [N, 1]``
    (reward after the step minus reward before it), for steps 1..T-2 of every episode."""
    eps = load_dataset(path).episodes()
    e, t = eps.shape
    fingers = eps["fingertip_positions"].reshape(e, t, 9)
    cube = eps["object_poses"].reshape(e, t, 7)
    reward = eps["next", "reward"][..., 0]
    x = torch.cat([fingers[:, 1:-1], fingers[:, :-2], cube[:, 1:-1], eps["action"][:, 1:-1]], -1).reshape(-1, 34)
    return x, (reward[:, 1:-1] - reward[:, :-2]).reshape(-1, 1)


def state_predictability(train: str, held: str, steps: int = 6000) -> dict:
    """Fit the MLP for ``steps`` Adam steps; the report with its eval R^2 and correlation every 2000."""
    torch.manual_seed(0)
    t0 = time.perf_counter()
    x, y = features(train)
    xe, ye = features(held)
    mu, sd, scale = x.mean(0), x.std(0) + 1e-6, y.std()
    net = nn.Sequential(nn.Linear(34, 256), nn.GELU(), nn.Linear(256, 256), nn.GELU(), nn.Linear(256, 256), nn.GELU(),
                        nn.Linear(256, 1))  # fmt: skip
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    curve = []
    for i in range(steps + 1):
        idx = torch.randint(0, x.shape[0], (512,))
        loss = ((net((x[idx] - mu) / sd) - y[idx] / scale) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i % 2000 == 0:
            with torch.no_grad():
                p = net((xe - mu) / sd) * scale
                r2 = float(1 - ((p - ye) ** 2).mean() / ye.var())
                corr = float(torch.corrcoef(torch.cat([p, ye], 1).T)[0, 1])
            curve.append({"step": i, "eval_r2": r2, "eval_corr": corr})
    return {"train": train, "eval": held, "train_steps": x.shape[0], "eval_steps": xe.shape[0],
            "change_std_m": float(ye.std()), "curve": curve, "wall_s": time.perf_counter() - t0}  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("train", type=str, help="the Push dataset folder fitted on")
    parser.add_argument("eval", type=str, help="the Push dataset folder measured on")
    parser.add_argument("--steps", type=int, default=6000, help="Adam steps (batch 512)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(json.dumps(state_predictability(args.train, args.eval, args.steps), indent=1))


if __name__ == "__main__":
    main()
