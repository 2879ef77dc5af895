"""Five hand-made 3-step one-finger plans from one Push state, scored three ways with a run's
"behind" dense reward (``shaped/fit_shaped.py ... behind``): the model's imagined return (slot
head, reward head), the reward head read on each plan's real frames re-encoded, and the true
dense reward from the simulator. The state: ``reset(seed=0)``, then three one-finger steps that
bring fingertip 0 down to pushing height about 11 cm from the cube (the others parked).

    python results/trifinger-push-dynamics/one-finger/hand_plans.py BEHIND_HEADS > OUT.json
"""

from __future__ import annotations

import json
import sys

import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from torchrl_compas.envs import COMPASEnv
from torchrl_compas.envs.trifinger import TriFingerEnv
from torchrl_compas.planning.mppi import ActionSequence
from torchrl_compas.planning.scripted import LOW, PushExpert, dense_push_reward, one_fingertip_subspace
from torchrl_compas.training.runs import load_run

WEIGHT = 0.33


def dense(env: TriFingerEnv) -> float:
    """``dense_push_reward`` with the behind term (``fit_shaped.py``'s behind reward), from the
    simulator's state."""
    cube = torch.from_numpy(env.data.qpos[env._cube_qpos[0] : env._cube_qpos[0] + 3].copy())
    fingers = torch.from_numpy(env.data.qpos[env._finger_qpos].reshape(3, 3).copy())
    return float(dense_push_reward(cube, fingers, WEIGHT, behind=True))


def main(run: str) -> dict:
    wm, dataset, _ = load_run(run, "cpu", None)
    sub = one_fingertip_subspace()
    imagined = TransformedEnv(COMPASEnv(wm.with_dynamics("slots"), dataset.data["pixels"][:4], seed=0), sub)
    env = TriFingerEnv("push", image_size=wm.config.tokenizer.image_size, labels=False, action_repeat=4)
    env.reset(seed=0)
    expert = PushExpert()

    def target(p) -> torch.Tensor:  # fingertip 0's target (m) -> its 3 action dimensions
        return expert.action_of(torch.tensor(p, dtype=torch.float64).view(1, 3).expand(3, 3))[:3]

    for p in [(0.06, 0.05, 0.1), (0.05, 0.052, LOW), (0.045, 0.052, LOW)]:
        env.step(sub.full_action(target(p)).numpy())
    state = (env.data.qpos.copy(), env.data.qvel.copy(), env.data.ctrl.copy())
    obs = env._obs()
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
        env.data.qpos[:], env.data.qvel[:], env.data.ctrl[:] = state
        env._mujoco.mj_forward(env.model, env.data)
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


if __name__ == "__main__":
    torch.set_grad_enabled(False)
    torch.set_num_threads(1)
    print(json.dumps(main(sys.argv[1]), indent=1))
