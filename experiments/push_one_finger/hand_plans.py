"""Five hand-made 3-step one-finger Push plans from one state, scored three ways: what the model
imagines of each against what really happens.

The scores use a run's "behind" dense reward (``experiments/push_shaped/fit_shaped.py ...
--behind``): the model's imagined return (slot head, reward head), the reward head read on each
plan's real frames re-encoded, and the true dense reward from the simulator (each plan from the
same saved state, ``TriFingerEnv.get_state`` / ``set_state``). The state: ``reset(seed=0)``, then
three one-finger steps that bring fingertip 0 down to pushing height about 11 cm from the cube
(the others parked).

    python experiments/push_one_finger/hand_plans.py BEHIND_HEADS > OUT.json

Outputs (JSON on stdout): ``results/trifinger-push-dynamics/one-finger/hand-plans-behind.json``.
"""

from __future__ import annotations

import argparse
import json

import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from torchrl_compas.envs import COMPASEnv
from torchrl_compas.envs.trifinger import TriFingerEnv
from torchrl_compas.envs.trifinger_expert import LOW, PushExpert, dense_push_reward, one_fingertip_subspace
from torchrl_compas.planning import ActionSequence
from torchrl_compas.training.runs import load_run

WEIGHT = 0.33


def dense(env: TriFingerEnv) -> float:
    """``dense_push_reward`` with the behind term (``fit_shaped.py``'s behind reward), from the
    simulator's state."""
    cube = torch.from_numpy(env.object_poses()[0, :3])
    fingers = torch.from_numpy(env.fingertip_positions())
    return float(dense_push_reward(cube, fingers, WEIGHT, behind=True))


@torch.no_grad()
def score_plans(run: str) -> dict:
    """The report: each plan's three returns and per-step rewards (see the module docstring)."""
    wm, dataset, _ = load_run(run, "cpu", None)
    sub = one_fingertip_subspace()
    imagined = TransformedEnv(COMPASEnv(wm.with_dynamics("slots"), dataset.data["pixels"][:4], seed=0), sub)
    env = TriFingerEnv("push", image_size=wm.config.tokenizer.image_size, labels=False, action_repeat=4)
    env.reset(seed=0)
    expert = PushExpert()

    def target(p) -> torch.Tensor:  # fingertip 0's target (m) -> its 3 action dimensions
        return expert.action_of(torch.tensor(p, dtype=torch.float64).view(1, 3).expand(3, 3))[:3]

    for p in [(0.06, 0.05, 0.1), (0.05, 0.052, LOW), (0.045, 0.052, LOW)]:
        obs, *_ = env.step(sub.full_action(target(p)).numpy())
    state = env.get_state()
    cube, tip = obs["object_poses"][0, :2].astype(float), obs["fingertip_positions"][0].astype(float)
    cx, cy = cube
    plans = {
        "hold still": [(tip[0], tip[1], LOW)] * 3,
        "over the cube to the point behind it": [(cx, cy, 0.13), (cx - 0.071, cy, 0.13), (cx - 0.071, cy, LOW)],
        "around the cube to the point behind it": [
            (cx + 0.02, cy + 0.08, LOW),
            (cx - 0.06, cy + 0.07, LOW),
            (cx - 0.071, cy, LOW),
        ],  # fmt: skip
        "up": [(tip[0], tip[1], 0.13)] * 3,
        "push away from the goal": [(cx - 0.03, cy, LOW)] * 3,
    }
    rows = {}
    for name, points in plans.items():
        actions = torch.stack([target(p) for p in points]).float()  # [3, 3]
        env.set_state(state)
        first = wm.tokenizer.encode(torch.from_numpy(obs["pixels"])[None])  # every plan from the same seeded slots
        slots = wm.slot_encoder.encode(first, generator=torch.Generator().manual_seed(0))[0]
        true, encoded = [], []
        for a in actions:
            o, *_ = env.step(sub.full_action(a).numpy())
            true.append(dense(env))
            slots = wm.slot_encoder.encode(wm.tokenizer.encode(torch.from_numpy(o["pixels"])[None]), slots=slots)[0]
            encoded.append(float(wm.reward_model.module(slots).view(-1)[0]))
        pixels = torch.from_numpy(obs["pixels"])[None].expand(2, -1, -1, -1)  # a batch of two: COMPASEnv's reset
        start = imagined.base_env.reset(TensorDict({"pixels": pixels}, batch_size=[2]))
        rollout = imagined.rollout(3, policy=ActionSequence(actions[None].expand(2, -1, -1)), auto_reset=False,
                                   tensordict=start, break_when_any_done=False)  # fmt: skip
        rows[name] = {"imagined_return": float(rollout["next", "reward"][0].sum()), "encoded_real_return": sum(encoded),
                      "true_return": sum(true), "true_per_step": true, "encoded_real_per_step": encoded}  # fmt: skip
    return {"run": run, "cube_xy": cube.tolist(), "fingertip0": tip.tolist(), "plans": rows}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=str, help='a Push run folder with "behind" heads (fit_shaped.py --behind)')
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(json.dumps(score_plans(args.run), indent=1))


if __name__ == "__main__":
    main()
