"""Does the trained Push model predict what a push does? 10 episodes x 30 steps of the scripted
expert (true cube pose) on the real env; for each transition the model (slot head and token head)
predicts the next cube-to-goal distance from the frame after the expert's action and after the
parked-fingers action. Where the cube really moved (> 3 mm), a model that knows pushing predicts
the expert's step closer to the goal than parking by about the real change. ``horizons``: the
same over k imagined steps, the expert's k recorded actions against k parked ones (from frame t,
where the cube moved > 1 cm in those k steps).

    python experiments/push_small/push_effect.py RUN > results/trifinger-push-small-4000/push-effect.json

RUN: the run folder of ``recipes/train.py experiment=push_cpu`` with refitted heads
(``recipes/fit_heads.py``), or of ``experiment=push_contact`` (its real env then steps at the
run's action repeat).

Outputs (JSON on stdout): ``results/trifinger-push-small-4000/push-effect.json``,
``.../finetune-expert-mix/push-effect.json`` and ``results/trifinger-push-contact/push-effect.json``.
"""

from __future__ import annotations

import argparse
import json

import torch
from tensordict import TensorDict

from torchrl_compas.envs import COMPASEnv, make_env
from torchrl_compas.envs.trifinger_expert import ParkedFingers, PushExpert
from torchrl_compas.training.config import env_kwargs
from torchrl_compas.training.runs import load_run


def corr(a: torch.Tensor, b: torch.Tensor) -> float:
    """Pearson's correlation of ``a [N]`` and ``b [N]`` (0 where either is constant)."""
    a, b = a - a.mean(), b - b.mean()
    return float((a * b).sum() / (a.norm() * b.norm() + 1e-12))


@torch.no_grad()
def push_effect(run: str) -> dict:
    """The report: the model's predicted distance changes against the real ones (see the module docstring)."""
    torch.manual_seed(0)
    wm, _, cfg = load_run(run, "cpu", None)  # the real env steps at the run's env.action_repeat
    env = make_env("trifinger_push", wm.config.tokenizer.image_size, max_episode_steps=30, **env_kwargs(cfg))
    env.set_seed(0)
    expert, parked = PushExpert(), ParkedFingers()
    pixels, a_expert, a_parked, d0, d1 = [], [], [], [], []
    for _ in range(10):
        td = env.reset()
        for _ in range(30):
            d0.append(float((td["object_poses"][0, :2].double() - expert.goal).norm()))
            a_expert.append(expert(td.clone())["action"])
            a_parked.append(parked(td.clone())["action"])
            pixels.append(td["pixels"].clone())
            td = env.step(td.set("action", a_expert[-1]))["next"]
            d1.append(-float(td["reward"]))
    pixels, d0, d1 = torch.stack(pixels), torch.tensor(d0), torch.tensor(d1)
    real = d1 - d0
    moved = real.abs() > 0.003
    a_expert, a_parked = torch.stack(a_expert), torch.stack(a_parked)
    out = {"run": run, "transitions": len(d0), "cube_moved": int(moved.sum()),
           "real_change_where_moved_m": float(real[moved].mean())}  # fmt: skip
    for head in ("slots", "tokens"):
        model_env = COMPASEnv(wm.with_dynamics(head), pixels[:4], seed=0)

        def predicted_distance(actions: torch.Tensor, model_env: COMPASEnv = model_env) -> torch.Tensor:
            start = model_env.reset(TensorDict({"pixels": pixels}, batch_size=[pixels.shape[0]]))
            return -model_env.step(start.set("action", actions))["next", "reward"].reshape(-1)

        after_expert = predicted_distance(a_expert)
        gain = after_expert - predicted_distance(a_parked)
        out[head] = {
            "corr_predicted_vs_real_next_distance": corr(after_expert, d1),
            "rmse_next_distance_m": float((after_expert - d1).pow(2).mean().sqrt()),
            "predicted_expert_minus_parked_where_moved_m": float(gain[moved].mean()),
            "predicted_expert_minus_parked_where_still_m": float(gain[~moved].mean()),
            "corr_predicted_gain_vs_real_change_where_moved": corr(gain[moved], real[moved]),
            "horizons": {k: k_steps(model_env, pixels, a_expert, a_parked, d0, d1, k) for k in (3, 5, 10)},
        }
    return out


def k_steps(model_env, pixels, a_expert, a_parked, d0, d1, k: int, episode_steps: int = 30) -> dict:
    """Imagined k-step distance change, expert's recorded actions minus k parked actions, against
    the real change over those k steps, from every start t with t + k <= episode_steps."""
    starts = torch.tensor([e * episode_steps + t for e in range(len(d0) // episode_steps)
                           for t in range(episode_steps - k + 1)])  # fmt: skip
    index = starts[:, None] + torch.arange(k)  # [S, k] rows of each start's k steps
    real = d1[index[:, -1]] - d0[starts]
    ends = {}
    for name, actions in (("expert", a_expert[index]), ("parked", a_parked[starts][:, None].expand(-1, k, -1))):
        td = model_env.reset(TensorDict({"pixels": pixels[starts]}, batch_size=[len(starts)]))
        for j in range(k):
            td = model_env.step(td.set("action", actions[:, j]))["next"]
        ends[name] = -td["reward"].reshape(-1)
    gain, moved = ends["expert"] - ends["parked"], real.abs() > 0.01
    return {"starts": len(starts), "cube_moved_over_1cm": int(moved.sum()),
            "real_change_where_moved_m": float(real[moved].mean()),
            "predicted_expert_minus_parked_where_moved_m": float(gain[moved].mean()),
            "corr_predicted_gain_vs_real_change_where_moved": corr(gain[moved], real[moved]),
            "corr_predicted_vs_real_distance_after_k": corr(ends["expert"], d1[index[:, -1]])}  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=str, help="a Push run folder (push_cpu with refitted heads, or push_contact)")
    args = parser.parse_args(argv)
    print(json.dumps(push_effect(args.run), indent=1))


if __name__ == "__main__":
    main()
