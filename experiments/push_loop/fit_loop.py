"""One refit of the model-based loop: how well do a Push run's heads predict the planner's own
episodes after refitting on them?

The reward and slot-space heads are fitted on 3-step rollouts (``fit_heads_rollout``) of the
run's expert-mix train split, the noisy-expert data and the planner's own episodes
(``collect_planner.py``; each repeated 5 times), all cut into 31-frame windows, with
``push_shaped/``'s dense planning reward (W = 0.33). The last eighth of the planner episodes is
held out and measured with the two eval splits, before and after.

    python experiments/push_loop/fit_loop.py RUN NOISY_TRAIN NOISY_EVAL OUT STEPS MEMBERS PLANNER.pt ... \
        [--behind]

``MEMBERS`` 0: OUT is a run folder with the refitted heads (``recipes/plan.py push --run OUT``) and
its ``heads.json``. ``MEMBERS`` M: OUT.pt holds M refits (seeds 0..M-1, each on a bootstrap
resample of the windows), the ensemble ``ensemble_plan.py`` plans with, and OUT-heads.json the
report. ``--behind``: the dense reward's fingertip term is measured to the point behind the cube
(``experiments/push_shaped/fit_shaped.py ... --behind``).

Outputs: the reports are ``results/trifinger-push-dynamics/loop/heads-*.json`` and
``one-finger/heads-round*.json``.
"""

from __future__ import annotations

import argparse
import copy
import functools
import json
import time
from pathlib import Path

import torch
from tensordict import TensorDict

from torchrl_compas.data import load_dataset
from torchrl_compas.envs.trifinger_expert import dense_push_reward
from torchrl_compas.training.config import dataset_path
from torchrl_compas.training.heads import encode_episodes, fit_heads_rollout, rollout_errors
from torchrl_compas.training.runs import load_run, save_refitted_run

WEIGHT, REPEAT, FRAMES = 0.33, 5, 31


def shaped_episodes(ep: TensorDict, behind: bool = False) -> TensorDict:
    """Episodes within 0.3 m of the goal, their reward replaced by the dense planning reward
    (``dense_push_reward``; ``behind``: its fingertip term to the point behind the cube)."""
    ep = ep[(ep["reward"].abs() <= 0.3).flatten(1).all(1)]
    cube, fingers = ep["object_poses"][:, 1:, 0, :3], ep["fingertip_positions"][:, 1:]  # frame t + 1
    reward = dense_push_reward(cube, fingers, WEIGHT, behind)
    return TensorDict({"slots": ep["slots"], "action": ep["action"], "reward": reward[..., None]}, ep.batch_size[:1])


def windows(ep: TensorDict) -> TensorDict:
    """Episodes ``[E]`` of T frames cut into non-overlapping windows of ``FRAMES`` frames."""
    t, out = ep["slots"].shape[1], []
    for a in range(0, t - FRAMES + 1, FRAMES):
        fields = {k: ep[k][:, a : a + FRAMES] for k in ("slots", "object_poses", "fingertip_positions")}
        fields |= {k: ep[k][:, a : a + FRAMES - 1] for k in ("action", "reward")}
        out.append(TensorDict(fields, [ep["slots"].shape[0]]))
    return torch.cat(out)


def encoded_dataset(wm, path) -> TensorDict:
    """A dataset's episodes encoded (slots), with their true states, cut into windows."""
    ep = encode_episodes(wm, load_dataset(path), seed=0)
    states = load_dataset(path).episodes()
    ep["object_poses"], ep["fingertip_positions"] = states["object_poses"], states["fingertip_positions"]
    return windows(ep)


@torch.no_grad()
def encoded_planner(wm, path) -> TensorDict:
    """``collect_planner.py``'s episodes ``[E, T]`` encoded: slot attention started from seed 0 at
    the first frame and from the previous frame's slots after it."""
    ep = torch.load(path, weights_only=False)
    e, t = ep.shape
    tokens = wm.tokenizer.encode(ep["pixels"].flatten(0, 1)).unflatten(0, (e, t))
    gen = torch.Generator().manual_seed(0)
    slots = [wm.slot_encoder.encode(tokens[:, 0], generator=gen)[0]]
    for i in range(1, t):
        slots.append(wm.slot_encoder.encode(tokens[:, i], slots=slots[-1])[0])
    fields = {"slots": torch.stack(slots, 1), "action": ep["action"][:, :-1], "reward": ep["reward"][:, 1:],
              "object_poses": ep["object_poses"], "fingertip_positions": ep["fingertip_positions"]}  # fmt: skip
    return TensorDict(fields, [e])


def refit(
    run: str, noisy_train: str, noisy_eval: str, out: str, steps: int, members: int, planner: list[str],
    behind: bool = False,
) -> None:  # fmt: skip
    """Refit the heads (or ``members`` bootstrap refits) and write them with the report."""
    shaped = functools.partial(shaped_episodes, behind=behind)
    wm, _, cfg = load_run(run, "cpu", None)
    plan = torch.cat([encoded_planner(wm, p) for p in planner])
    held_out = max(1, plan.shape[0] // 8)
    parts = [encoded_dataset(wm, dataset_path(cfg, "train")), encoded_dataset(wm, noisy_train)]
    train = torch.cat([shaped(p) for p in parts] + [shaped(plan[:-held_out])] * REPEAT)
    held = {"expert-mix eval": shaped(encoded_dataset(wm, dataset_path(cfg, "eval"))),
            "noisy-expert eval": shaped(encoded_dataset(wm, noisy_eval)),
            "planner, held out": shaped(plan[-held_out:])}  # fmt: skip
    report = {"run": run, "planner": planner, "behind": behind, "steps": steps, "members": members,
              "train_windows": train.shape[0],
              "before": {k: rollout_errors(wm, v, (1, 3)) for k, v in held.items()}}  # fmt: skip
    t0 = time.perf_counter()
    if members == 0:
        fit_heads_rollout(wm, train, horizon=3, steps=steps, seed=0)
        report["after"] = {k: rollout_errors(wm, v, (1, 3)) for k, v in held.items()}
        save_refitted_run(run, out, wm)
    else:
        states = []
        for m in range(members):
            member = copy.deepcopy(wm)
            pick = torch.randint(0, train.shape[0], (train.shape[0],), generator=torch.Generator().manual_seed(100 + m))
            fit_heads_rollout(member, train[pick], horizon=3, steps=steps, seed=m)
            states.append({"slot_dynamics": member.slot_dynamics.state_dict(),
                           "reward": member.reward_model.module.state_dict()})  # fmt: skip
        torch.save(states, out)
    report["fit_wall_s"] = time.perf_counter() - t0
    path = Path(out) / "heads.json" if members == 0 else Path(str(out).removesuffix(".pt") + "-heads.json")
    path.write_text(json.dumps(report, indent=1))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=str, help="the Push run folder whose heads are refitted")
    parser.add_argument("noisy_train", type=str, help="the noisy-expert train split (push_shaped/collect_noisy.py)")
    parser.add_argument("noisy_eval", type=str, help="the noisy-expert eval split")
    parser.add_argument("out", type=str, help="MEMBERS 0: a run folder to write; else a .pt file")
    parser.add_argument("steps", type=int, help="fitting steps (per member)")
    parser.add_argument("members", type=int, help="0: one refit of the heads; M: M bootstrap refits (an ensemble)")
    parser.add_argument("planner", type=str, nargs="+", help="collect_planner.py's .pt files")
    parser.add_argument("--behind", action="store_true", help="the fingertip term to the point behind the cube")
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    refit(args.run, args.noisy_train, args.noisy_eval, args.out, args.steps, args.members, args.planner, args.behind)


if __name__ == "__main__":
    main()
