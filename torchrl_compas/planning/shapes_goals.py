"""Object-centric goal reaching on 2D Shapes: from a start scene to the scene of a goal image.

A task is a start scene and the scene after ``n`` random moves that each change it; its optimum
is the breadth-first-search distance on the true simulator (at most ``n``). An episode gives the
policy the real frame and the goal frame at every step, and succeeds when the env's true positions
equal the goal's, within ``budget`` steps. Policies: a goal planner in slot space (any
``TensorDictModule`` that writes an action from ``pixels`` and ``goal_pixels``), random actions,
and the optimum itself.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.utils import step_mdp
from tqdm.auto import tqdm

from torchrl_compas import keys as K
from torchrl_compas.envs.shapes import START_POSITIONS, Shapes2DEnv, shortest_moves
from torchrl_compas.planning.stats import mean_ci, wilson_ci

GOAL_PIXELS = "goal_pixels"
"""Where an episode writes the goal frame ``uint8 [3, H, W]`` for the policy."""


@dataclass(frozen=True)
class GoalTask:
    """A start scene, a goal scene (``int64 [n, 2]`` cells each) and the fewest moves between them."""

    start: torch.Tensor
    goal: torch.Tensor
    optimum: int


def make_goal_tasks(count: int, goal_steps: int, *, num_objects: int = 5, seed: int = 0) -> list[GoalTask]:
    """``count`` tasks whose goals lie ``goal_steps`` random scene-changing moves from their
    starts (the same tasks for every policy: a function of ``seed`` and ``goal_steps``).

    Examples:
        >>> tasks = make_goal_tasks(3, 2, seed=0)
        >>> [t.optimum for t in tasks]
        [2, 2, 2]
    """
    if goal_steps < 1 or count < 1:
        raise ValueError(f"goal_steps and count must be >= 1; got {goal_steps} and {count}.")
    env = Shapes2DEnv(image_size=20, num_objects=num_objects)
    gen = torch.Generator().manual_seed(int(seed) * 1000 + int(goal_steps))
    tasks = []
    while len(tasks) < count:
        cells = torch.randperm(25, generator=gen)[:num_objects]
        start = torch.stack([cells // 5, cells % 5], dim=1)
        goal = start
        for _ in range(goal_steps):
            while True:
                moved = env.move(goal, int(torch.randint(0, 4 * num_objects, (), generator=gen)))
                if not torch.equal(moved, goal):
                    break
            goal = moved
        path = shortest_moves(start, goal, goal_steps)
        if path:  # an empty path: the moves undid each other
            tasks.append(GoalTask(start, goal, len(path)))
    return tasks


def run_goal_episode(
    env: Shapes2DEnv,
    task: GoalTask,
    policy: Callable[[TensorDictBase], TensorDictBase] | None,
    budget: int,
    *,
    generator: torch.Generator | None = None,
    on_step: Callable[[TensorDictBase], None] | None = None,
) -> dict[str, Any]:
    """One goal-reaching episode of at most ``budget`` steps.

    ``policy`` reads ``pixels`` and :data:`GOAL_PIXELS` and writes ``action`` (None: uniformly
    random actions from ``generator``); ``on_step(td)`` sees each step's tensordict after the
    policy acted. Returns ``{"success", "steps", "frames" uint8 [T + 1, 3, H, W], "actions"}``,
    ``steps`` the moves made (``budget`` on failure).
    """
    goal_frame = env.render_positions(task.goal)
    td = env.reset(TensorDict({START_POSITIONS: task.start}, batch_size=[]))
    frames, actions = [td.get(K.PIXELS)], []
    n_actions = env.action_spec.shape[-1]
    for _ in range(budget):
        if torch.equal(env.positions, task.goal):
            break
        td.set(GOAL_PIXELS, goal_frame)
        if policy is None:
            a = int(torch.randint(0, n_actions, (), generator=generator))
            td.set(K.ACTION, torch.nn.functional.one_hot(torch.tensor(a), n_actions).bool())
        else:
            td = policy(td)
        if on_step is not None:
            on_step(td)
        actions.append(int(td.get(K.ACTION).float().argmax()))
        td = step_mdp(env.step(td), keep_other=False)
        frames.append(td.get(K.PIXELS))
    success = torch.equal(env.positions, task.goal)
    return {"success": success, "steps": len(actions) if success else budget,
            "frames": torch.stack(frames), "actions": actions}  # fmt: skip


def goal_reaching(
    tasks: list[GoalTask],
    policy: Callable[[TensorDictBase], TensorDictBase] | None,
    budget: int,
    *,
    image_size: int,
    num_objects: int = 5,
    seed: int = 0,
    progress: bool = False,
) -> dict[str, Any]:
    """Every task once with ``policy`` (None: random actions seeded by ``seed``).

    Returns ``{"success_rate": (rate, low, high)`` (Wilson 95%), ``"steps": (mean, low, high)``
    over the successes (Student-t 95%; None without one), ``"optimum"`` (mean BFS moves),
    ``"successes"``, ``"episode_steps"``, ``"wall_s"``, ``"actions_per_s"``}.
    """
    env = Shapes2DEnv(image_size=image_size, num_objects=num_objects)
    gen = torch.Generator().manual_seed(int(seed))
    bar = None
    if progress:
        bar = tqdm(total=len(tasks), desc="goal episodes", unit="ep", dynamic_ncols=True)
    wins, steps, actions = [], [], 0
    t0 = time.perf_counter()
    for task in tasks:
        out = run_goal_episode(env, task, policy, budget, generator=gen)
        wins.append(bool(out["success"]))
        steps.append(out["steps"])
        actions += len(out["actions"])
        if bar is not None:
            bar.update(1)
    wall = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    won = [s for s, w in zip(steps, wins, strict=True) if w]
    return {
        "success_rate": wilson_ci(sum(wins), len(wins)),
        "steps": mean_ci([float(s) for s in won]) if won else None,
        "optimum": sum(t.optimum for t in tasks) / len(tasks),
        "successes": wins,
        "episode_steps": steps,
        "wall_s": wall,
        "actions_per_s": actions / wall if wall > 0 else float("nan"),
    }
