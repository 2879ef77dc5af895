from __future__ import annotations

import itertools

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import OneHot

from torchrl_compas import COMPASConfig, make_compas_world_model
from torchrl_compas.envs import COMPASEnv
from torchrl_compas.envs.shapes import DIRECTIONS, Shapes2DEnv, move_cells, shortest_moves
from torchrl_compas.planning import GoalBeamPlanner, goal_planning_policy, matched_distance
from torchrl_compas.planning.shapes_goals import GOAL_PIXELS, make_goal_tasks, run_goal_episode

N_OBJECTS = 3  # the tiny preset's K = 3 slots, one per object


def _slots(positions: torch.Tensor) -> torch.Tensor:
    """Toy slots [3, 16]: slot k = (10 * one-hot of object k, row, col, zeros)."""
    slots = torch.zeros(N_OBJECTS, 16)
    slots[:, :N_OBJECTS] = 10 * torch.eye(N_OBJECTS)
    slots[:, 3:5] = positions.float()
    return slots


class GridMoves(nn.Module):
    """The true 2D Shapes dynamics on toy slots: the optimum is known (breadth-first search)."""

    def forward(self, slots, action):
        lead = slots.shape[:-2]
        flat = slots.reshape(-1, N_OBJECTS, 16)
        pos = flat[:, :, 3:5].round().long()
        a = action.reshape(-1, action.shape[-1]).argmax(-1)
        obj = a // 4
        b = torch.arange(flat.shape[0])
        target = pos[b, obj] + DIRECTIONS[a % 4]
        inside = ((target >= 0) & (target < 5)).all(-1)
        free = ~(pos == target[:, None]).all(-1).any(-1)
        ok = inside & free
        new = pos.clone()
        new[b[ok], obj[ok]] = target[ok]
        out = flat.clone()
        out[:, :, 3:5] = new.float()
        return out.reshape(*lead, N_OBJECTS, 16)


def _grid_env() -> COMPASEnv:
    transition = TensorDictModule(GridMoves(), in_keys=["slots", "action"], out_keys=[("next", "slots")])
    wm = make_compas_world_model(COMPASConfig.tiny(), OneHot(4 * N_OBJECTS), transition=transition)
    return COMPASEnv(wm, torch.zeros(1, 3, 16, 16, dtype=torch.uint8))


def test_matched_distance_ignores_slot_order_and_measures_the_rest():
    goal = torch.randn(4, 5)
    perms = torch.stack([goal[list(p)] for p in itertools.permutations(range(4))])
    assert torch.allclose(matched_distance(perms, goal), torch.zeros(len(perms)), atol=1e-5)
    moved = goal.clone()
    moved[2] += 1.0  # one slot off by 1 in every dim: distance mean_d 1 = 1
    assert matched_distance(moved[None], goal).item() == pytest.approx(1.0, abs=1e-4)
    with pytest.raises(ValueError, match="agree in K and D"):
        matched_distance(torch.randn(2, 3, 5), goal)


def test_shortest_moves_is_the_true_optimum():
    start = torch.tensor([[0, 0], [0, 1], [4, 4]])
    # object 0 is boxed in by the wall and object 1: down is its only way to the right
    goal = torch.tensor([[0, 2], [0, 1], [4, 4]])
    path = shortest_moves(start, goal, 6)
    assert len(path) == 4  # down, right, right, up
    cells = tuple(tuple(p) for p in start.tolist())
    for a in path:
        cells = move_cells(cells, a)
    assert cells == tuple(tuple(p) for p in goal.tolist())
    assert shortest_moves(start, goal, 3) is None  # not within 3 moves
    assert shortest_moves(start, start, 0) == []
    env = Shapes2DEnv(image_size=20, num_objects=3)
    for a in range(12):  # the tuple moves are the env's moves
        assert move_cells(cells, a) == tuple(tuple(p) for p in env.move(goal, a).tolist())


def test_goal_tasks_are_reproducible_and_their_optimum_is_at_most_n():
    a = make_goal_tasks(6, 3, num_objects=N_OBJECTS, seed=1)
    b = make_goal_tasks(6, 3, num_objects=N_OBJECTS, seed=1)
    assert all(torch.equal(x.goal, y.goal) and torch.equal(x.start, y.start) for x, y in zip(a, b, strict=True))
    for t in a:
        assert 1 <= t.optimum <= 3 and t.optimum == len(shortest_moves(t.start, t.goal, 3))


@pytest.mark.parametrize("goal_steps", [1, 2, 3])
def test_the_goal_planner_reaches_goals_in_the_fewest_moves_with_true_dynamics(goal_steps):
    env = _grid_env()
    planner = GoalBeamPlanner(env, planning_horizon=3, beam_width=12)
    for task in make_goal_tasks(4, goal_steps, num_objects=N_OBJECTS, seed=0):
        td = TensorDict({"slots": _slots(task.start)}, batch_size=[])
        goal = _slots(task.goal)
        moves = 0
        while matched_distance(td["slots"][None], goal).item() > 1e-6 and moves < 10:
            td.set("goal_slots", goal)
            td = planner(td)
            assert td["action"].sum() == 1  # a one-hot
            td = env.step(td).get("next").select("slots")
            moves += 1
        assert moves == task.optimum, (task, moves)


def test_the_plan_is_the_shortest_and_its_imagined_states_are_kept():
    env = _grid_env()
    planner = GoalBeamPlanner(env, planning_horizon=3, beam_width=144)
    start = torch.tensor([[0, 0], [2, 2], [4, 4]])
    goal = torch.tensor([[0, 1], [2, 2], [4, 4]])  # one move: object 0 right
    td = planner(TensorDict({"slots": _slots(start), "goal_slots": _slots(goal)}, batch_size=[]))
    assert td["action"].argmax().item() == 1
    plan = planner.last_plan
    assert plan["actions"].tolist() == [1] and plan["distance"] == pytest.approx(0.0, abs=1e-6)
    assert torch.equal(plan["imagined"]["slots"][-1], _slots(goal))
    with pytest.raises(ValueError, match="goal slots"):
        planner(TensorDict({"slots": _slots(start)}, batch_size=[]))
    with pytest.raises(ValueError, match="beam_width"):
        GoalBeamPlanner(env, beam_width=0)


def test_a_goal_episode_with_a_compas_model_acts_in_the_real_envs_spec():
    torch.manual_seed(0)
    cfg = COMPASConfig.tiny()
    real = Shapes2DEnv(image_size=20, num_objects=N_OBJECTS)
    cfg.tokenizer = type(cfg.tokenizer)(image_size=20, vocab_size=32, hidden=16)
    wm = make_compas_world_model(cfg, OneHot(4 * N_OBJECTS)).eval()
    imagined = COMPASEnv(wm, decode_pixels=True)
    planner = GoalBeamPlanner(imagined, planning_horizon=2, beam_width=3)
    policy = goal_planning_policy(imagined, planner, action_spec=real.action_spec)
    task = make_goal_tasks(1, 1, num_objects=N_OBJECTS, seed=0)[0]
    seen = []

    def check(td):
        assert real.action_spec.is_in(td["action"])
        assert td["goal_slots"].shape == (cfg.slots.num_slots, cfg.slots.slot_dim)
        seen.append(planner.last_plan["imagined"]["pixels"].shape[1:])

    with torch.no_grad():
        out = run_goal_episode(real, task, policy, budget=2, on_step=check)
    assert out["frames"].shape == (len(out["actions"]) + 1, 3, 20, 20)
    assert seen and all(s == (3, 20, 20) for s in seen)
    assert torch.equal(out["frames"][0], real.render_positions(task.start))
    # the random policy reaches a one-move goal sometimes, never in fewer moves than the optimum
    for seed in range(5):
        r = run_goal_episode(real, task, None, budget=6, generator=torch.Generator().manual_seed(seed))
        assert r["steps"] >= task.optimum
        assert r["success"] == torch.equal(real.positions, task.goal)
    assert GOAL_PIXELS == "goal_pixels"
