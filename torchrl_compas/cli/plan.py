"""Plan with a trained COMPAS world model, one subcommand per task: ``push``, closed-loop control of
TriFinger Push, and ``goals``, goal images on 2D Shapes (``python recipes/plan.py TASK --help``).

    python recipes/plan.py push --run runs/trifinger_push-small-seed0   # CEM, MPPI (slot head), references
    python recipes/plan.py push --run RUN --planners cem mppi --dynamics tokens slots --episodes 20
    python recipes/plan.py push --preset tiny --episodes 2 --steps 5      # untrained smoke run (no RUN)
    python recipes/plan.py goals --run runs/shapes-small-seed0 --goal-steps 1 2 3 4 5 6   # Shapes goal images

**push.** A ``CEMPlanner`` (TorchRL's) or ``ReturnMPPIPlanner`` imagines in
:class:`~torchrl_compas.envs.COMPASEnv` and controls the real env through a TorchRL ``Collector``:
every step encodes the camera frame, plans ``--horizon`` steps ahead with the reward head, and
applies the first action. ``--warm-start --init-std S`` starts both at their previous plan with
std S (local moves; CEM is then :class:`ReturnCEMPlanner`). The default head is the slot-space
one (``model.dynamics=slots`` at training): the token head decodes every imagined frame token by
token and plans two orders of magnitude slower (``--dynamics tokens`` to measure it). Reported
over ``--episodes`` seeded episodes (the same initial states for every policy), against the random policy, fingertips
parked above the arena (the cube stays where it starts) and a scripted expert that reads the true
cube pose: the final cube-to-goal distance (Push's reward is minus
that distance) and the return, with 95% Student-t intervals, and the planning speed.

**goals.** For each ``n`` of ``--goal-steps``, ``--episodes`` tasks: a start scene and the scene
after ``n`` random moves. A beam search in slot space (:class:`GoalBeamPlanner`) minimises the
Hungarian-matched distance between imagined slots and the goal frame's slots, executes the first
action and plans again, for at most ``--budget`` steps (default ``2n + 2``). Reported: the success
rate (the env's true positions equal the goal's; Wilson 95%) and the steps used, against random
actions and the breadth-first-search optimum on the true simulator.

Writes OUT/plan.json and OUT/plan.md (and, with ``--gif``, one episode as OUT/plan_*.gif: the
real frame, the goal, and the planner's imagined best rollout at each step).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from functools import partial
from pathlib import Path

import torch
from torchrl.data import Bounded, OneHot
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import step_mdp

from torchrl_compas import COMPASConfig, make_compas_world_model
from torchrl_compas.config import TokenizerConfig
from torchrl_compas.data.collect import env_options
from torchrl_compas.envs import COMPASEnv, make_env
from torchrl_compas.envs.shapes import Shapes2DEnv
from torchrl_compas.envs.trifinger import push_goal_frame
from torchrl_compas.envs.trifinger_expert import LOW, ParkedFingers, PushExpert, one_fingertip_subspace
from torchrl_compas.io.files import write_text
from torchrl_compas.metrics import evaluate
from torchrl_compas.planning import GoalBeamPlanner, control, goal_planning_policy, make_planner, planning_policy
from torchrl_compas.planning.shapes_goals import goal_reaching, make_goal_tasks, run_goal_episode
from torchrl_compas.planning.stats import mean_ci, wilson_ci
from torchrl_compas.report import write_evaluation
from torchrl_compas.report.images import frame_strip, save_gif
from torchrl_compas.training.config import collection_options
from torchrl_compas.training.runs import claim_report_folder, load_run

PUSH_POLICIES = ("cem", "mppi", "random", "parked", "scripted")
GOAL_POLICIES = ("beam", "random")


def _ci(values) -> str:
    m, lo, hi = mean_ci(list(values))
    return f"{m:.3f} [{lo:.3f}, {hi:.3f}]"


def _ci_of(ci: tuple[float, float, float]) -> str:
    m, lo, hi = ci
    return f"{m:+.3f} [{lo:+.3f}, {hi:+.3f}]"


def _untrained(args) -> tuple:
    torch.manual_seed(args.seed)
    cfg = COMPASConfig.tiny() if args.preset == "tiny" else COMPASConfig.paper_trifinger()
    size = 20 if args.env == "shapes" else 32
    if args.preset == "tiny":
        cfg.tokenizer = TokenizerConfig(image_size=size, vocab_size=32, hidden=16)
    cfg.dynamics = dataclasses.replace(cfg.dynamics, kind="slots")
    spec = OneHot(20) if args.env == "shapes" else Bounded(-1.0, 1.0, shape=(9,))
    return make_compas_world_model(cfg, spec).to(args.device).eval(), cfg.tokenizer.image_size


# ------------------------------------------------------------------------------ TriFinger Push
def _env_options(args) -> dict:
    """The real env's ``action_repeat`` and drawn arms: those the run's data was collected with."""
    return env_options(args.action_repeat, args.arms)


def _searched(args, env):
    """``env`` as the planners search it: with ``--one-finger``, fingertip 0's 3 (xyz) or 2 (xy,
    at the pushing height) dimensions only."""
    if not args.one_finger:
        return env
    return TransformedEnv(env, one_fingertip_subspace(height=None if args.one_finger == "xyz" else LOW))


def _planner(name: str, args, searched, generator: torch.Generator):
    """``--planners``' cem or mppi over ``searched`` with the command line's settings: CEM is
    TorchRL's (mean 0, std 1 at every call), or with ``--warm-start`` :class:`ReturnCEMPlanner`."""
    return make_planner(name, searched, horizon=args.horizon, optim_steps=args.optim_steps, candidates=args.candidates,
                        top_k=args.top_k, generator=generator, init_std=args.init_std,
                        warm_start=args.warm_start)  # fmt: skip


def push_gif(args, world_model, head: str, frames, size: int, out: Path) -> Path:
    """One MPPI episode: real frame | goal | the imagined frames of the refined plan."""
    stepping = world_model.with_dynamics(head)
    imagined = COMPASEnv(stepping, frames, seed=args.seed, device=args.device)
    gen = torch.Generator(device=args.device).manual_seed(args.seed)
    planner = _planner("mppi", args, _searched(args, imagined), gen)
    real = _searched(args, make_env("trifinger_push", size, max_episode_steps=args.steps, **_env_options(args)))
    policy = planning_policy(imagined, planner, action_spec=real.action_spec)
    real.set_seed(args.seed)
    td = real.reset()
    goal = torch.from_numpy(push_goal_frame(size))  # uint8 [3, S, S], the cube at the goal
    rows = []
    for _ in range(args.steps):
        td = policy(td)
        plan = planner.last_plan["actions"]  # [H, A]
        slots = td.get("slots")
        pics = []
        with world_model.fixed_slot_init(args.seed + 1):
            for a in plan:
                a = real.transform.full_action(a) if args.one_finger else a
                slots = stepping.step(slots, a).get("slots")
                pics.append(world_model.render_slots(slots))
        pics = (torch.stack(pics).clamp(0, 1) * 255).round().to(torch.uint8)
        captions = ["now", "goal", *(f"imagined {k + 1}" for k in range(len(pics)))]
        rows.append(frame_strip(torch.cat([td.get("pixels")[None], goal[None], pics]), scale=3, captions=captions))
        td = step_mdp(real.step(td), keep_other=False)
    real.close()
    path = out / f"plan_push_mppi_{head}.gif"
    steps = [f"real step {i + 1} of {len(rows)}" for i in range(len(rows))]
    save_gif(path, torch.stack(rows).permute(0, 3, 1, 2), fps=4, scale=1, captions=steps)
    return path


def drift(world_model, dataset, horizons, seed: int, out: Path) -> tuple[list[str], dict]:
    """How far each head's imagined slots drift from the re-encoded real frames (the
    Hungarian-matched distance of each prediction to its own target, :func:`evaluate`'s
    ``distance``), with HITS@1 on the full pool, pessimistic ties. Each head's evaluation (and,
    for the token head, its decoded rollout figures) goes to OUT/eval-HEAD-head/."""
    heads = ["tokens"] + (["slots"] if world_model.slot_dynamics is not None else [])
    res = {h: evaluate(world_model.with_dynamics(h), dataset, horizons=horizons, seed=seed, progress=True)
           for h in heads}  # fmt: skip
    for h in heads:
        write_evaluation(out / f"eval-{h}-head", res[h], world_model.with_dynamics(h), dataset,
                         title=f"COMPAS ({h} head) on {dataset.env}")  # fmt: skip
    pool = res["tokens"]["protocol"]["pool_size"]
    lines = [
        "| horizon | " + " | ".join(f"{h} head: distance / HITS@1" for h in heads) + " | copy: distance / HITS@1 |",
        "|---|" + "---|" * (len(heads) + 1),
    ]
    for k in horizons:
        cells = [f"{res[h]['model'][k]['distance']:.4f} / {res[h]['model'][k]['hits_at_1']:.2f}" for h in heads]
        c = res["tokens"]["copy"][k]
        lines.append(f"| {k} | " + " | ".join(cells) + f" | {c['distance']:.4f} / {c['hits_at_1']:.2f} |")
    lines += ["", f"Drift: mean Hungarian-matched slot distance of the k-step prediction to the re-encoded real "
                  f"frame k steps ahead; HITS@1 over the full pool of {pool} eval episodes, pessimistic ties, "
                  f"seed {seed}.", ""]  # fmt: skip
    return lines, {h: {str(k): v for k, v in r["model"].items()} for h, r in res.items()} | {
        "copy": {str(k): v for k, v in res["tokens"]["copy"].items()}
    }


def push_main(args, world_model, frames, size: int, source: str, out: Path, dataset=None) -> None:
    heads = args.dynamics or (["slots"] if world_model.slot_dynamics is not None else ["tokens"])
    planners = args.planners or ["cem", "mppi", "random", "parked", "scripted"]

    def make_real_env(planner: bool = False):
        env = make_env("trifinger_push", size, max_episode_steps=args.steps, **_env_options(args))
        return _searched(args, env) if planner else env

    real_spec = make_real_env(planner=True).action_spec  # actions in the real env's dtype and bounds
    results: dict[str, dict] = {}
    for name in planners:
        for head in heads if name in ("cem", "mppi") else [None]:
            if name == "random":
                key, policy = "random", None
            elif name == "parked":
                key, policy = "fingers parked (the cube stays put)", ParkedFingers()
            elif name == "scripted":
                key, policy = "scripted expert (true cube pose)", PushExpert()
            else:
                stepping = world_model.with_dynamics(head)  # shares every parameter with world_model
                imagined = COMPASEnv(stepping, frames, seed=args.seed, device=args.device)
                searched = _searched(args, imagined)
                gen = torch.Generator(device=args.device).manual_seed(args.seed)
                planner = _planner(name, args, searched, gen)
                key, policy = f"{name} ({head} dynamics)", planning_policy(imagined, planner, action_spec=real_spec)
            make = partial(make_real_env, planner=name in ("cem", "mppi"))
            r = control(make, policy, episodes=args.episodes, steps=args.steps, seed=args.seed, progress=True)
            r["final_distance"] = (-r["final_reward"][0], r["final_reward"][1])
            r["final_distance_ci"] = mean_ci([-f for f in r["final_rewards"]])
            r["return_ci"] = mean_ci(r["returns"])
            results[key] = r
            speed = f", {r['actions_per_s']:.2f} actions/s" if "actions_per_s" in r else ""
            print(f"{key}: final cube-to-goal distance {_ci(-f for f in r['final_rewards'])} m, "
                  f"return {_ci(r['returns'])}{speed}, {r['wall_s']:.0f} s")  # fmt: skip

    # paired differences of the final distance (the same initial states): against random actions,
    # and against parked fingertips (the cube stays where it starts: a planner that only keeps
    # still reaches it, so control shows as a negative difference to it)
    refs = {ref: key for ref, key in (("random", "random"), ("parked", "fingers parked (the cube stays put)"))
            if key in results}  # fmt: skip
    for key, r in results.items():
        for ref, ref_key in refs.items():
            if ref_key != key:
                pairs = zip(r["final_rewards"], results[ref_key]["final_rewards"], strict=True)
                r[f"final_distance_minus_{ref}_ci"] = mean_ci([ref_reward - reward for reward, ref_reward in pairs])
    lines = [
        "| policy | final cube-to-goal distance (m), mean [95% CI] | "
        + "".join(f"minus {ref}, paired | " for ref in refs)
        + "return, mean [95% CI] | actions/s | wall (s) |",
        "|---|---|" + "---|" * len(refs) + "---|---|---|",
    ]
    for key, r in results.items():
        speed = f"{r['actions_per_s']:.2f}" if "actions_per_s" in r and key.startswith(("cem", "mppi")) else "-"
        paired = "".join(f"{_ci_of(r[f'final_distance_minus_{ref}_ci'])} | " if f"final_distance_minus_{ref}_ci" in r
                         else "- | " for ref in refs)  # fmt: skip
        lines.append(f"| {key} | {_ci(-f for f in r['final_rewards'])} | {paired}{_ci(r['returns'])} | {speed} | "
                     f"{r['wall_s']:.0f} |")  # fmt: skip
    repeat = f" of {args.action_repeat} control periods" if args.action_repeat != 1 else ""
    mppi = (f", CEM (ReturnCEMPlanner) and MPPI warm-started, initial std {args.init_std:g}" if args.warm_start
            else f", MPPI initial std {args.init_std:g}")  # fmt: skip
    one = (f"; CEM and MPPI move fingertip 0 only ({args.one_finger}), the others parked (--one-finger)"
           if args.one_finger else "")  # fmt: skip
    caption = (f"TriFinger Push, {args.episodes} episodes x {args.steps} steps{repeat} (seed {args.seed}, the same "
               f"initial states for every policy); model: {source}; horizon {args.horizon}, "
               f"{args.candidates} candidates, {args.optim_steps} refinements, CEM top-{args.top_k}{mppi}{one}. "
               f"95% CIs: Student t over episodes; paired: the per-episode difference of final distances.")  # fmt: skip
    text = "\n".join(["### Planning: TriFinger Push", "", *lines, "", caption, ""])
    if args.drift and dataset is not None:
        drift_lines, results["drift"] = drift(world_model, dataset, [1, 3, 5], args.seed, out)
        text += "\n".join(["", "### Drift of imagined slots", "", *drift_lines])
    gifs = []
    if args.gif:
        gifs = [str(push_gif(args, world_model, heads[0], frames, size, out))]
    _write(args, out, text, results, source, gifs)


# ---------------------------------------------------------------------------- 2D Shapes goals
def shapes_gif(args, world_model, task, budget: int, size: int, out: Path, head: str, real_spec) -> Path:
    """One goal episode: real frame | goal | the planner's imagined best sequence (padded). Its
    own planning env decodes every imagined frame (token head), which the timed runs do not."""
    imagined = COMPASEnv(world_model.with_dynamics(head), seed=args.seed, device=args.device,
                         decode_pixels=head == "tokens")  # fmt: skip
    planner = GoalBeamPlanner(imagined, args.horizon, args.beam)
    policy = goal_planning_policy(imagined, planner, action_spec=real_spec)

    env = Shapes2DEnv(image_size=size)
    goal = env.render_positions(task.goal)
    rows = []

    def record(td):
        imagined = planner.last_plan["imagined"]
        pics = imagined.get("pixels") if "pixels" in imagined.keys() else world_model.render_slots(imagined["slots"])
        pics = (pics.clamp(0, 1) * 255).round().to(torch.uint8)
        blank = torch.full((args.horizon - pics.shape[0], 3, size, size), 255, dtype=torch.uint8)
        rows.append(frame_strip(torch.cat([td.get("pixels")[None], goal[None], pics, blank]), scale=3,
                                captions=captions))  # fmt: skip

    captions = ["now", "goal", *(f"imagined {k + 1}" for k in range(args.horizon))]
    ep = run_goal_episode(env, task, policy, budget, on_step=record)
    last = frame_strip(torch.cat([ep["frames"][-1:], goal[None], torch.full((args.horizon, 3, size, size), 255,
                                                                            dtype=torch.uint8)]), scale=3,
                       captions=["end", "goal", *[""] * args.horizon])  # fmt: skip
    rows.append(last)
    path = out / f"plan_shapes_goal_{head}.gif"
    outcome = "reached" if ep["success"] else "not reached"
    steps = [f"step {i + 1}" for i in range(len(rows) - 1)] + [f"end: goal {outcome}"] * 2
    save_gif(path, torch.stack(rows + [last]).permute(0, 3, 1, 2), fps=2, scale=1, captions=steps)
    return path


def shapes_main(args, world_model, size: int, source: str, out: Path) -> None:
    heads = args.dynamics or ["tokens"]
    planners = args.planners or ["beam", "random"]
    num_objects = 5
    results: dict[str, dict] = {}
    gifs = []
    lines = [
        "| goal moves n | optimum (BFS moves) | policy | success rate [95% CI] | steps used (successes) | actions/s |",
        "|---|---|---|---|---|---|",
    ]
    real_spec = make_env("shapes", size).action_spec
    for n in args.goal_steps:
        budget = 2 * n + 2 if args.budget is None else args.budget
        tasks = make_goal_tasks(args.episodes, n, num_objects=num_objects, seed=args.seed)
        optimum = [float(t.optimum) for t in tasks]
        best = {"success_rate": wilson_ci(len(tasks), len(tasks)), "steps": mean_ci(optimum)}
        row: dict[str, dict] = {"optimum (BFS)": best}
        for name in planners:
            for head in heads if name == "beam" else [None]:
                if name == "random":
                    key, policy = "random", None
                else:
                    stepping = world_model.with_dynamics(head)
                    imagined = COMPASEnv(stepping, seed=args.seed, device=args.device)
                    planner = GoalBeamPlanner(imagined, args.horizon, args.beam)
                    policy = goal_planning_policy(imagined, planner, action_spec=real_spec)
                    key = f"beam search ({head} dynamics)"
                r = goal_reaching(tasks, policy, budget, image_size=size, num_objects=num_objects, seed=args.seed,
                                  progress=True)  # fmt: skip
                row[key] = r
                rate, lo, hi = r["success_rate"]
                steps = "-" if r["steps"] is None else f"{r['steps'][0]:.2f}"
                print(f"n={n} {key}: success {rate:.2f} [{lo:.2f}, {hi:.2f}], steps {steps}, {r['wall_s']:.0f} s")
                if args.gif and name == "beam" and n == max(args.goal_steps) and not gifs:
                    gifs.append(str(shapes_gif(args, world_model, tasks[0], budget, size, out, head, real_spec)))
        results[str(n)] = row
        for key, r in row.items():
            rate, lo, hi = r["success_rate"]
            steps = "-" if r["steps"] is None else f"{r['steps'][0]:.2f}"
            speed = f"{r['actions_per_s']:.1f}" if key.startswith("beam") else "-"
            lines.append(f"| {n} | {sum(optimum) / len(optimum):.2f} | {key} | {rate:.2f} [{lo:.2f}, {hi:.2f}] | "
                         f"{steps} | {speed} |")  # fmt: skip
    budget_text = "2n + 2" if args.budget is None else args.budget
    caption = (f"2D Shapes goal images, {args.episodes} tasks per n (seed {args.seed}, the same tasks for every "
               f"policy); budget {budget_text} steps; model: {source}; beam search horizon "
               f"{args.horizon}, width {args.beam}, cost: Hungarian-matched slot distance to the goal frame. "
               f"Success: the env's true positions equal the goal's (Wilson 95% CI).")  # fmt: skip
    text = "\n".join(["### Planning: 2D Shapes goal images", "", *lines, "", caption, ""])
    _write(args, out, text, results, source, gifs)


def _write(args, out: Path, text: str, results: dict, source: str, gifs: list) -> None:
    print(text)
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "plan.md", text)
    report = {"config": vars(args) | {"run": source, "out": str(out)}, "results": results, "gifs": gifs}
    write_text(out / "plan.json", json.dumps(report, indent=2, default=str))
    print(f"report: {out / 'plan.md'}" + "".join(f"\ngif: {g}" for g in gifs))


def _common_options(p: argparse.ArgumentParser, policies: tuple[str, ...], planners_help: str, dynamics_help: str,
                    episodes_help: str) -> None:  # fmt: skip
    """The options both tasks take (their help texts, planners and heads are the task's)."""
    p.add_argument("--run", type=Path, default=None, help="a run folder of recipes/train.py or a folder of export.py")
    p.add_argument("--preset", choices=("tiny", "paper"), default="tiny", help="untrained model when no --run")
    p.add_argument("--planners", nargs="+", choices=policies, default=None, metavar="POLICY", help=planners_help)
    p.add_argument(
        "--dynamics",
        nargs="+",
        choices=("tokens", "slots"),
        default=None,
        metavar="HEAD",
        help=f"tokens or slots: {dynamics_help}",
    )
    p.add_argument("--episodes", type=int, default=20, help=episodes_help)
    p.add_argument("--horizon", type=int, default=3, help="planning horizon (imagined steps)")


def _output_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--gif", action="store_true", help="write one episode's GIF")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu")
    p.add_argument("--data-root", default=None, help="where the run's datasets are (default: its config's)")
    p.add_argument("--collect", action="store_true", help="collect a missing eval split first (the run's own)")
    p.add_argument("--out", type=Path, default=None, help="report folder (default: RUN/plans, else runs/plan)")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier report in the report folder")


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description="Plan with a COMPAS world model: TriFinger Push or Shapes goals.")
    tasks = parser.add_subparsers(dest="task", required=True, metavar="{push,goals}")

    push = tasks.add_parser("push", help="closed-loop control of TriFinger Push (a trifinger_push run)",
                            description="Closed-loop control of TriFinger Push with CEM and MPPI, against random "
                                        "actions, parked fingertips and a scripted expert.")  # fmt: skip
    _common_options(push, PUSH_POLICIES, planners_help=f"{' '.join(PUSH_POLICIES)} (default all)",
                    dynamics_help="the heads to plan with (default: the slot head if trained, else tokens)",
                    episodes_help="seeded episodes")  # fmt: skip
    push.add_argument("--steps", type=int, default=30, help="real env steps per episode")
    push.add_argument("--candidates", type=int, default=64, help="CEM / MPPI candidates")
    push.add_argument("--optim-steps", type=int, default=3, help="CEM / MPPI refinements")
    push.add_argument("--top-k", type=int, default=8, help="CEM elites")
    push.add_argument("--init-std", type=float, default=1.0,
                      help="the initial action std of MPPI (and of CEM with --warm-start)")  # fmt: skip
    push.add_argument(
        "--one-finger",
        nargs="?",
        const="xyz",
        choices=["xyz", "xy"],
        default=None,
        help="CEM and MPPI search fingertip 0's target only, the other two held parked, as the scripted "
        "expert uses the fingers: xyz (the default; 3 action dimensions instead of 9) or xy (2, at the pushing "
        "height)",
    )
    push.add_argument("--warm-start", action="store_true",
                      help="CEM and MPPI start each step at their previous plan shifted by one step, with "
                           "std --init-std (CEM is then ReturnCEMPlanner: TorchRL's starts at 0, std 1)")  # fmt: skip
    push.add_argument("--drift", action="store_true", help="also measure each head's drift at 1/3/5 steps")
    push.add_argument("--action-repeat", type=int, default=None,
                      help="control periods per action of the real env (default: the run's env.action_repeat, "
                           "else 1)")  # fmt: skip
    _output_options(push)

    goals = tasks.add_parser("goals", help="goal images on 2D Shapes (a shapes run)",
                             description="Reach 2D Shapes goal images with a beam search in slot space, against "
                                         "random actions and the breadth-first-search optimum.")  # fmt: skip
    _common_options(goals, GOAL_POLICIES, planners_help=f"{' '.join(GOAL_POLICIES)} (default both)",
                    dynamics_help="the heads to plan with (default: tokens)", episodes_help="tasks per n")  # fmt: skip
    goals.add_argument("--goal-steps", type=int, nargs="+", default=[1, 2, 3, 4, 5, 6],
                       help="n: random moves from the start scene to the goal")  # fmt: skip
    goals.add_argument("--budget", type=int, default=None, help="steps per goal episode (default 2n + 2)")
    goals.add_argument("--beam", type=int, default=16, help="beam width")
    _output_options(goals)
    return parser


@torch.no_grad()
def main(argv: list[str] | None = None) -> None:
    args = make_parser().parse_args(argv)
    push = args.task == "push"
    args.env = "trifinger_push" if push else "shapes"
    positive = ("episodes", "horizon") + (("steps", "candidates", "optim_steps", "top_k", "action_repeat") if push
                                          else ("beam", "budget"))  # fmt: skip
    for name in positive:
        if getattr(args, name) is not None and getattr(args, name) < 1:
            raise SystemExit(f"--{name.replace('_', '-')} must be >= 1; got {getattr(args, name)}.")
    if push and not (args.init_std > 0 and math.isfinite(args.init_std)):
        raise SystemExit(f"--init-std must be a finite number > 0; got {args.init_std}.")
    if not push and any(n < 1 for n in args.goal_steps):
        raise SystemExit(f"--goal-steps must be >= 1; got {args.goal_steps}.")
    if args.out is not None:
        out = args.out
    elif args.run is None:
        out = Path("runs/plan")
    else:  # a run's or an export's own plans/ folder: its files stay as they are
        out = args.run / "plans"
    try:  # before any work: never among a run's files, never over an earlier report unasked
        claim_report_folder(out, ("plan.md", "plan.json"), overwrite=args.overwrite)
    except FileExistsError as err:
        raise SystemExit(str(err)) from None

    frames = dataset = None
    if args.run is not None:
        try:
            world_model, dataset, cfg = load_run(args.run, args.device, args.data_root, collect=args.collect)
        except FileNotFoundError as err:
            raise SystemExit(str(err)) from None
        env = cfg["env"]["name"]
        if env != args.env:
            other = {"trifinger_push": "push", "shapes": "goals"}.get(env)
            fix = f" (plan.py {other} plans with it)" if other else ""
            raise SystemExit(f"plan.py {args.task} needs a {args.env} run; {args.run} trained on {env}{fix}.")
        trained_repeat = collection_options(cfg)["action_repeat"]
        if not push and trained_repeat != 1:
            raise SystemExit(f"{args.run} trained on data with env.action_repeat={trained_repeat}; shapes goals "
                             f"move one cell per action.")  # fmt: skip
        if push and args.action_repeat is not None and args.action_repeat != trained_repeat:
            raise SystemExit(
                f"--action-repeat {args.action_repeat} but {args.run} trained on data with env.action_repeat="
                f"{trained_repeat}: its model predicts one action's effect over {trained_repeat} periods."
            )
        if push:
            args.action_repeat = trained_repeat
            args.arms = collection_options(cfg)["arms"]
        frames = dataset.data["pixels"][: min(256, dataset.data.shape[0])]
        size = world_model.config.tokenizer.image_size
        source = str(args.run)
    else:
        if push:
            args.action_repeat = 1 if args.action_repeat is None else args.action_repeat
            args.arms = False  # an untrained model has no data to match: the plain env
        world_model, size = _untrained(args)
        source = f"untrained {args.preset} model"
    if args.dynamics and "slots" in args.dynamics and world_model.slot_dynamics is None:
        raise SystemExit("--dynamics slots needs a model trained with the slot-space head (model.dynamics=slots).")
    if push:
        push_main(args, world_model, frames, size, source, out, dataset)
    else:
        shapes_main(args, world_model, size, source, out)


if __name__ == "__main__":
    main()
