"""Can the trained Push model tell a good action sequence from a bad one?

From start states of expert-mix episodes (the scripted expert, a random action at half the steps;
the real env at the run's action repeat), draw C random action sequences of H steps, as a
planner's first iteration does, and score each twice: by the model's imagined return (slot head,
reward head) and by its true return, simulated from the env's saved state
(``TriFingerEnv.get_state`` / ``set_state`` / ``simulate``). Per start state: the rank
correlation of the two (``scipy.stats.spearmanr``) and the true return of the model's best
candidate against the candidates' mean and the true best (what one step of "pick the best
imagined candidate" gains). The same for a third score, the reward head read on the real frames
of each candidate, re-encoded (slot attention started at the previous frame's slots): what the
reward head and the encoder would rank with a perfect slot-space head (``*_encoded_real``).

    python experiments/push_contact/candidates.py RUN [--starts 40] [--candidates 64] [--horizon 3] \\
        [--dynamics slots|tokens] [--local-std STD] [--space all|xyz] > OUT.json

``--local-std`` > 0 draws local candidates instead: the current fingertip targets plus a Gaussian
random walk of that std per step (in action units), clipped to the action box; what a
warm-started planner with a small std explores. ``--space xyz``: the candidates move fingertip 0
only, the other two held parked (``plan.py push --one-finger``'s subspace), what a one-finger planner
explores.

Outputs (JSON on stdout): ``results/trifinger-push-contact/candidates-*.json`` and
``results/trifinger-push-dynamics/candidates-*.json``. Spearman's correlation uses average ranks
for tied returns (candidates that never touch the cube tie); a start whose true (or imagined)
returns all tie has no correlation (``null``), and the means over starts skip it
(``spearman_defined_starts`` counts the others).
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import torch
from scipy.stats import spearmanr
from tensordict import TensorDict

from torchrl_compas.envs import COMPASEnv
from torchrl_compas.envs.trifinger import TriFingerEnv
from torchrl_compas.envs.trifinger_expert import PushExpert, one_fingertip_subspace
from torchrl_compas.planning import ActionSequence
from torchrl_compas.training.config import collection_options
from torchrl_compas.training.runs import load_run

SPEARMAN_KEYS = ("spearman", "spearman_encoded_real")


def spearman(a: torch.Tensor, b: torch.Tensor) -> float | None:
    """Spearman's rank correlation of ``a [C]`` and ``b [C]``; None where either is constant."""
    if a.unique().numel() == 1 or b.unique().numel() == 1:
        return None
    return float(spearmanr(a.numpy(), b.numpy()).statistic)


def true_returns(env: TriFingerEnv, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each candidate ``actions [C, H, 9]`` simulated from the env's current state, which is
    restored after each: the returns ``[C]`` and the frames ``[C, H, 3, S, S]``."""
    state = env.get_state()
    out, frames = [], []
    for seq in actions:
        total, seen = 0.0, []
        for a in seq:
            total += env.simulate(a)
            seen.append(env.frame())
        out.append(total)
        frames.append(np.stack(seen))
        env.set_state(state)
    return np.array(out), np.stack(frames)


@torch.no_grad()
def score_candidates(run: str, starts: int = 40, c: int = 64, h: int = 3, dynamics: str = "slots",
                     local: float = 0.0, space: str = "all") -> dict:  # fmt: skip
    """The report: per start state and averaged over them (see the module docstring)."""
    if space not in ("all", "xyz"):
        raise ValueError(f"space must be 'all' or 'xyz'; got {space!r}.")
    torch.manual_seed(0)
    wm, dataset, cfg = load_run(run, "cpu", None)
    repeat = collection_options(cfg)["action_repeat"]
    size = wm.config.tokenizer.image_size
    model_env = COMPASEnv(wm.with_dynamics(dynamics), dataset.data["pixels"][:4], seed=0)
    env = TriFingerEnv("push", image_size=size, labels=False, action_repeat=repeat)
    expert, rng = PushExpert(), np.random.default_rng(0)
    rows = []
    for s in range(starts):
        obs, _ = env.reset(seed=1000 + s)
        for _ in range(int(rng.integers(0, 12))):  # a few expert-mix steps: fingertips near the cube
            if rng.random() < 0.5:
                a = rng.uniform(-1, 1, 9)
            else:
                a = expert(TensorDict({k: torch.from_numpy(np.asarray(obs[k])) for k in expert.in_keys}))["action"]
                a = a.numpy()
            obs, *_ = env.step(a)
        dim = 3 if space == "xyz" else 9
        if local > 0:  # the current targets plus a random walk
            current = env.action_of_targets()
            actions = np.clip(current[:dim] + rng.normal(0, local, (c, h, dim)).cumsum(1), -1, 1)
        else:
            actions = rng.uniform(-1, 1, (c, h, dim))
        if space == "xyz":
            actions = one_fingertip_subspace().full_action(torch.from_numpy(actions).float()).numpy()
        actions = actions.astype(np.float32)
        real, frames = true_returns(env, actions)
        real = torch.from_numpy(real)
        start = model_env.reset(TensorDict({"pixels": torch.from_numpy(obs["pixels"])[None].expand(c, -1, -1, -1)},
                                           batch_size=[c]))  # fmt: skip
        rollout = model_env.rollout(h, policy=ActionSequence(torch.from_numpy(actions)), auto_reset=False,
                                    tensordict=start, break_when_any_done=False)  # fmt: skip
        imagined = rollout["next", "reward"].sum(1).reshape(-1).double()
        slots, encoded = start["slots"], torch.zeros(c, dtype=torch.float64)
        for t in range(h):  # the real frames, re-encoded: a perfect slot-space head's rollout
            slots = wm.slot_encoder.encode(wm.tokenizer.encode(torch.from_numpy(frames[:, t])), slots=slots)[0]
            encoded += wm.reward_model.module(slots).view(-1).double()
        pick, pick_real = int(imagined.argmax()), int(encoded.argmax())
        rows.append({"spearman": spearman(imagined, real), "true_of_pick": float(real[pick]),
                     "spearman_encoded_real": spearman(encoded, real),
                     "true_of_pick_encoded_real": float(real[pick_real]),
                     "true_mean": float(real.mean()), "true_best": float(real.max()),
                     "true_spread": float(real.max() - real.min())})  # fmt: skip
    summary = {}
    for k in rows[0]:
        values = [r[k] for r in rows if r[k] is not None]
        summary[k] = float(np.mean(values)) if values else math.nan
    summary["spearman_defined_starts"] = sum(r["spearman"] is not None for r in rows)
    summary["pick_minus_mean_per_step_m"] = (summary["true_of_pick"] - summary["true_mean"]) / h
    summary["best_minus_mean_per_step_m"] = (summary["true_best"] - summary["true_mean"]) / h
    encoded_gain = summary["true_of_pick_encoded_real"] - summary["true_mean"]
    summary["pick_encoded_real_minus_mean_per_step_m"] = encoded_gain / h
    return {"run": run, "dynamics": dynamics, "starts": starts, "candidates": c, "horizon": h, "action_repeat": repeat,
            "local_std": local, "space": space, "mean_over_starts": summary, "per_start": rows}  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=str, help="a Push run folder (recipes/train.py, or one with refitted heads)")
    parser.add_argument("--starts", type=int, default=40, help="start states (expert-mix episodes)")
    parser.add_argument("--candidates", type=int, default=64, help="C, random action sequences per start")
    parser.add_argument("--horizon", type=int, default=3, help="H, steps per sequence")
    parser.add_argument("--dynamics", choices=("slots", "tokens"), default="slots", help="the model's head")
    parser.add_argument("--local-std", type=float, default=0.0,
                        help="> 0: candidates are the current targets plus a random walk of this std")  # fmt: skip
    parser.add_argument("--space", choices=("all", "xyz"), default="all",
                        help="xyz: the candidates move fingertip 0 only, the others parked")  # fmt: skip
    args = parser.parse_args(argv)
    report = score_candidates(args.run, args.starts, args.candidates, args.horizon, args.dynamics, args.local_std,
                              args.space)  # fmt: skip
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
