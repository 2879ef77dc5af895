"""Does the trained Push model predict what a push does? 10 episodes x 30 steps of the scripted
expert (true cube pose) on the real env; for each transition the model (slot head and token head)
predicts the next cube-to-goal distance from the frame after the expert's action and after the
parked-fingers action. Where the cube really moved (> 3 mm), a model that knows pushing predicts
the expert's step closer to the goal than parking by about the real change.

    python results/trifinger-push-small-4000/push_effect.py RUN > results/trifinger-push-small-4000/push-effect.json

RUN: the run folder of `recipes/train.py experiment=push_cpu` with refitted heads (`recipes/fit_heads.py`).
"""

from __future__ import annotations

import json
import sys

import torch
from tensordict import TensorDict

from torchrl_compas.envs import COMPASEnv, make_env
from torchrl_compas.planning.scripted import ParkedFingers, PushExpert
from torchrl_compas.training.runs import load_run


def corr(a: torch.Tensor, b: torch.Tensor) -> float:
    a, b = a - a.mean(), b - b.mean()
    return float((a * b).sum() / (a.norm() * b.norm() + 1e-12))


def main(run: str) -> dict:
    torch.manual_seed(0)
    wm, _, _ = load_run(run, "cpu", None)
    env = make_env("trifinger_push", wm.config.tokenizer.image_size, max_episode_steps=30)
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
    out = {"run": run, "transitions": len(d0), "cube_moved": int(moved.sum()),
           "real_change_where_moved_m": float(real[moved].mean())}  # fmt: skip
    for head in ("slots", "tokens"):
        model_env = COMPASEnv(wm.with_dynamics(head), pixels[:4], seed=0)

        def predicted_distance(actions: torch.Tensor, model_env: COMPASEnv = model_env) -> torch.Tensor:
            start = model_env.reset(TensorDict({"pixels": pixels}, batch_size=[pixels.shape[0]]))
            return -model_env.step(start.set("action", actions))["next", "reward"].reshape(-1)

        after_expert = predicted_distance(torch.stack(a_expert))
        gain = after_expert - predicted_distance(torch.stack(a_parked))
        out[head] = {
            "corr_predicted_vs_real_next_distance": corr(after_expert, d1),
            "rmse_next_distance_m": float((after_expert - d1).pow(2).mean().sqrt()),
            "predicted_expert_minus_parked_where_moved_m": float(gain[moved].mean()),
            "predicted_expert_minus_parked_where_still_m": float(gain[~moved].mean()),
            "corr_predicted_gain_vs_real_change_where_moved": corr(gain[moved], real[moved]),
        }
    return out


if __name__ == "__main__":
    torch.set_grad_enabled(False)
    print(json.dumps(main(sys.argv[1]), indent=1))
