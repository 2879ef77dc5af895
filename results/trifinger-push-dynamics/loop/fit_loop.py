"""One refit of the model-based loop: a Push run's reward and slot-space heads fitted on 3-step
rollouts (``fit_heads_rollout``) of the run's expert-mix train split, the noisy-expert data and the
planner's own episodes (``collect_planner.py``; each repeated 5 times), all cut into 31-frame
windows, with ``shaped/``'s dense planning reward (W = 0.33). The last eighth of the planner
episodes is held out and measured with the two eval splits, before and after.

    python results/trifinger-push-dynamics/loop/fit_loop.py RUN NOISY_TRAIN NOISY_EVAL OUT STEPS MEMBERS PLANNER.pt ...
        [--behind]

``MEMBERS`` 0: OUT is a run folder with the refitted heads (``recipes/plan.py --run OUT``).
``MEMBERS`` M: OUT.pt holds M refits (seeds 0..M-1, each on a bootstrap resample of the windows),
the ensemble ``ensemble_plan.py`` plans with. ``--behind``: the dense reward's fingertip term is
measured to the point behind the cube (``shaped/fit_shaped.py ... behind``).
"""

from __future__ import annotations

import copy
import functools
import json
import sys
import time
from pathlib import Path

import torch
from tensordict import TensorDict

from torchrl_compas.data import load_dataset
from torchrl_compas.planning.scripted import dense_push_reward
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
    ep = encode_episodes(wm, load_dataset(path), seed=0)
    states = load_dataset(path).episodes()
    ep["object_poses"], ep["fingertip_positions"] = states["object_poses"], states["fingertip_positions"]
    return windows(ep)


@torch.no_grad()
def encoded_planner(wm, path) -> TensorDict:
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


def main(
    run: str, noisy_train: str, noisy_eval: str, out: str, steps: int, members: int, planner: list[str],
    behind: bool = False,
) -> None:  # fmt: skip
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


if __name__ == "__main__":
    torch.set_num_threads(2)
    a = [x for x in sys.argv[1:] if x != "--behind"]
    main(a[0], a[1], a[2], a[3], int(a[4]), int(a[5]), a[6:], "--behind" in sys.argv)
