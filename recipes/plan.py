"""Plan with a trained COMPAS world model on TriFinger Push: ``python recipes/plan.py --run RUN``.

    python recipes/plan.py --run runs/trifinger_push-paper-seed0             # CEM, MPPI, random; both heads
    python recipes/plan.py --run RUN --planners cem --dynamics slots --episodes 20
    python recipes/plan.py --preset tiny --episodes 2 --steps 5              # untrained smoke run (no RUN)

A ``CEMPlanner`` (TorchRL's) or ``ReturnMPPIPlanner`` imagines in :class:`~torchrl_compas.envs.COMPASEnv`
(token-space dynamics, or the slot-space head when the run trained one: ``model.dynamics=slots``)
and controls the real env through a TorchRL ``Collector``: every step encodes the camera frame,
plans ``--horizon`` steps ahead with the reward head, and applies the first action. Reported over
``--episodes`` seeded episodes (the same initial states for every planner), against the random
policy: the final cube-to-goal distance (Push's reward is minus that distance), the return, and
the planning speed in actions per second. Writes OUT/plan.json and OUT/plan.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import torch
from torchrl.data import Bounded

from torchrl_compas import COMPASConfig, make_compas_world_model
from torchrl_compas.envs import COMPASEnv, make_env
from torchrl_compas.planning import CEMPlanner, ReturnMPPIPlanner, control, planning_policy
from torchrl_compas.training.runs import load_run


def main() -> None:
    parser = argparse.ArgumentParser(description="CEM / MPPI control of TriFinger Push with a COMPAS world model.")
    parser.add_argument("--run", type=Path, default=None, help="a trifinger_push run folder of recipes/train.py")
    parser.add_argument("--preset", choices=("tiny", "paper"), default="tiny", help="untrained model when no --run")
    parser.add_argument("--planners", nargs="+", choices=("cem", "mppi", "random"), default=["cem", "mppi", "random"])
    parser.add_argument("--dynamics", nargs="+", choices=("tokens", "slots"), default=None,
                        help="heads to plan with (default: every head the model has)")  # fmt: skip
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--steps", type=int, default=30, help="real env steps per episode")
    parser.add_argument("--horizon", type=int, default=3)
    parser.add_argument("--candidates", type=int, default=32)
    parser.add_argument("--optim-steps", type=int, default=2)
    parser.add_argument("--top-k", type=int, default=4, help="CEM elites")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--data-root", default=None)
    parser.add_argument("--out", type=Path, default=None, help="report folder (default: the run's, else runs/plan)")
    args = parser.parse_args()

    if args.run is not None:
        world_model, dataset, cfg = load_run(args.run, args.device, args.data_root)
        if cfg["env"]["name"] != "trifinger_push":
            raise SystemExit(f"--run must be a trifinger_push run; {args.run} trained on {cfg['env']['name']}.")
        frames = dataset.data["pixels"][: min(256, dataset.data.shape[0])]
        size = world_model.config.tokenizer.image_size
    else:
        torch.manual_seed(args.seed)
        cfg_model = COMPASConfig.tiny() if args.preset == "tiny" else COMPASConfig.paper_trifinger()
        if args.preset == "tiny":
            from torchrl_compas.config import TokenizerConfig

            cfg_model.tokenizer = TokenizerConfig(image_size=32, vocab_size=32, hidden=16)
        cfg_model.dynamics = dataclasses.replace(cfg_model.dynamics, kind="slots")
        world_model = make_compas_world_model(cfg_model, Bounded(-1.0, 1.0, shape=(9,))).to(args.device).eval()
        size, frames = cfg_model.tokenizer.image_size, None
    heads = args.dynamics or (["tokens", "slots"] if world_model.slot_dynamics is not None else ["tokens"])

    def make_real_env():
        return make_env("trifinger_push", size, max_episode_steps=args.steps)

    results: dict[str, dict] = {}
    for head in heads:
        stepping = world_model.with_dynamics(head)  # shares every parameter with world_model
        for name in args.planners:
            if name == "random":
                if "random" in results:
                    continue
                key, policy = "random", None
            else:
                imagined = COMPASEnv(stepping, frames, seed=args.seed, device=args.device)
                if name == "cem":
                    planner = CEMPlanner(imagined, args.horizon, args.optim_steps, args.candidates, args.top_k)
                else:
                    gen = torch.Generator(device=args.device).manual_seed(args.seed)
                    planner = ReturnMPPIPlanner(
                        imagined, args.horizon, args.optim_steps, args.candidates, generator=gen
                    )
                real_spec = make_real_env().action_spec  # actions in the real env's dtype and bounds
                key, policy = f"{name} ({head} dynamics)", planning_policy(imagined, planner, action_spec=real_spec)
            r = control(make_real_env, policy, episodes=args.episodes, steps=args.steps, seed=args.seed, progress=True)
            r["final_distance"] = (-r["final_reward"][0], r["final_reward"][1])
            results[key] = r
            speed = f", {r['actions_per_s']:.2f} actions/s" if "actions_per_s" in r else ""
            print(f"{key}: final cube-to-goal distance {r['final_distance'][0]:.4f} ± {r['final_distance'][1]:.4f} m, "
                  f"return {r['return'][0]:.3f} ± {r['return'][1]:.3f}{speed}")  # fmt: skip

    lines = [
        "| policy | final cube-to-goal distance (m) | return | planning speed (actions/s) |",
        "|---|---|---|---|",
    ]
    for key, r in results.items():
        speed = f"{r['actions_per_s']:.2f}" if "actions_per_s" in r else "-"
        lines.append(f"| {key} | {r['final_distance'][0]:.4f} ± {r['final_distance'][1]:.4f} | "
                     f"{r['return'][0]:.3f} ± {r['return'][1]:.3f} | {speed} |")  # fmt: skip
    source = str(args.run) if args.run is not None else f"untrained {args.preset} model"
    caption = (f"TriFinger Push, {args.episodes} episodes x {args.steps} steps (seed {args.seed}); model: {source}; "
               f"horizon {args.horizon}, {args.candidates} candidates, {args.optim_steps} refinements.")  # fmt: skip
    text = "\n".join(["### Planning", "", *lines, "", caption, ""])
    print(text)
    out = args.out or (args.run if args.run is not None else Path("runs/plan"))
    out.mkdir(parents=True, exist_ok=True)
    (out / "plan.md").write_text(text)
    report = {"config": vars(args) | {"run": source, "out": str(out)}, "results": results}
    (out / "plan.json").write_text(json.dumps(report, indent=2, default=str))
    print(f"report: {out / 'plan.md'}")


if __name__ == "__main__":
    torch.set_grad_enabled(False)
    main()
