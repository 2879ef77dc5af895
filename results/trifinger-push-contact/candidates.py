"""Can the trained Push model tell a good action sequence from a bad one? From start states of
expert-mix episodes (the scripted expert, a random action at half the steps; the real env at the
run's action repeat), draw C random action sequences of H steps, as a planner's first iteration
does, and score each twice: by the model's imagined return (slot head, reward head) and by its
true return, simulating it from a copy of the MuJoCo state. Per start state: the rank correlation
of the two, and the true return of the model's best candidate against the candidates' mean and
the true best (what one step of "pick the best imagined candidate" gains). The same for a third
score, the reward head read on the real frames of each candidate, re-encoded (slot attention
started at the previous frame's slots): what the reward head and the encoder would rank with a
perfect slot-space head (``*_encoded_real``).

    python results/trifinger-push-contact/candidates.py RUN [STARTS] [C] [H] [slots|tokens] [LOCAL_STD] [xyz] > OUT.json

``LOCAL_STD`` > 0 draws local candidates instead: the current fingertip targets plus a Gaussian
random walk of that std per step (in action units), clipped to the action box; what a warm-started
planner with a small std explores. ``xyz``: the candidates move fingertip 0 only, the other two
held parked (``plan.py --one-finger``'s subspace), what a one-finger planner explores.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import torch
from tensordict import TensorDict

from torchrl_compas.envs import COMPASEnv
from torchrl_compas.envs.trifinger import TriFingerEnv
from torchrl_compas.planning.mppi import ActionSequence
from torchrl_compas.planning.scripted import PushExpert, one_fingertip_subspace
from torchrl_compas.training.config import collection_options
from torchrl_compas.training.runs import load_run


def ranks(x: torch.Tensor) -> torch.Tensor:
    return x.argsort().argsort().double()


def spearman(a: torch.Tensor, b: torch.Tensor) -> float:
    a, b = ranks(a) - ranks(a).mean(), ranks(b) - ranks(b).mean()
    return float((a * b).sum() / (a.norm() * b.norm() + 1e-12))


def true_returns(env: TriFingerEnv, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each candidate ``actions [C, H, 9]`` simulated from the env's current state: the returns
    ``[C]`` and the frames ``[C, H, 3, S, S]``."""
    qpos, qvel, ctrl = env.data.qpos.copy(), env.data.qvel.copy(), env.data.ctrl.copy()
    out, frames = [], []
    for seq in actions:
        total, seen = 0.0, []
        for a in seq:
            env.data.ctrl[:] = env._targets_from_action(a)
            env._mujoco.mj_step(env.model, env.data, nstep=10 * env.action_repeat)
            total += env._reward()
            seen.append(env._render()[0])
        out.append(total)
        frames.append(np.stack(seen))
        env.data.qpos[:], env.data.qvel[:], env.data.ctrl[:] = qpos, qvel, ctrl
        env._mujoco.mj_forward(env.model, env.data)
    return np.array(out), np.stack(frames)


def main(run: str, starts: int = 40, c: int = 64, h: int = 3, dynamics: str = "slots", local: float = 0.0,
         space: str = "all") -> dict:  # fmt: skip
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
            current = 2 * (env.data.ctrl - env._ctrl_lo) / (env._ctrl_hi - env._ctrl_lo) - 1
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
    keys = rows[0].keys()
    summary = {k: float(np.mean([r[k] for r in rows])) for k in keys}
    summary["pick_minus_mean_per_step_m"] = (summary["true_of_pick"] - summary["true_mean"]) / h
    summary["best_minus_mean_per_step_m"] = (summary["true_best"] - summary["true_mean"]) / h
    encoded_gain = summary["true_of_pick_encoded_real"] - summary["true_mean"]
    summary["pick_encoded_real_minus_mean_per_step_m"] = encoded_gain / h
    return {"run": run, "dynamics": dynamics, "starts": starts, "candidates": c, "horizon": h, "action_repeat": repeat,
            "local_std": local, "space": space, "mean_over_starts": summary, "per_start": rows}  # fmt: skip


if __name__ == "__main__":
    torch.set_grad_enabled(False)
    args = [int(x) for x in sys.argv[2:5]] + sys.argv[5:6] + [float(x) for x in sys.argv[6:7]] + sys.argv[7:8]
    print(json.dumps(main(sys.argv[1], *args), indent=1))
