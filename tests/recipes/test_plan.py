"""``recipes/plan.py``: ``push`` (TriFinger Push control) and ``goals`` (2D Shapes goal images)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest
import torch
from PIL import Image

from tests import preloaded
from torchrl_compas.cli import plan as plan_cli
from torchrl_compas.planning import ReturnCEMPlanner, ReturnMPPIPlanner
from torchrl_compas.planning import factory as planner_factory

ROOT = Path(__file__).resolve().parents[2]
PLAN = ROOT / "recipes" / "plan.py"


def _plan_recipe():
    """The ``compas-plan`` command's module (``recipes/plan.py`` runs its ``main``)."""
    return plan_cli


def _parse_error(plan, argv: list[str], capsys) -> str:
    """``plan.main(argv)`` exits with argparse's usage error (status 2): its message."""
    with pytest.raises(SystemExit) as exit_:
        plan.main(argv)
    assert exit_.value.code == 2
    return capsys.readouterr().err


def test_each_task_has_only_its_own_options(capsys):
    plan = _plan_recipe()
    helps = {}
    for task in ("push", "goals"):
        with pytest.raises(SystemExit) as exit_:
            plan.main([task, "--help"])
        assert exit_.value.code == 0
        helps[task] = capsys.readouterr().out
    push_only = ("--steps", "--candidates", "--optim-steps", "--top-k", "--init-std", "--one-finger", "--warm-start",
                 "--drift", "--action-repeat")  # fmt: skip
    goals_only = ("--goal-steps", "--budget", "--beam")
    shared = ("--run", "--preset", "--planners", "--dynamics", "--episodes", "--horizon", "--gif", "--seed", "--out")
    for option in shared:
        assert option in helps["push"] and option in helps["goals"], option
    for option in push_only:
        assert option in helps["push"] and option not in helps["goals"], option
    for option in goals_only:
        assert option in helps["goals"] and option not in helps["push"], option
    for text in helps.values():  # no help text has to say which task it is for
        assert "Push:" not in text and "Shapes:" not in text and "--env" not in text
    # the defaults of each task, as before the split
    push = vars(plan.make_parser().parse_args(["push"]))
    push_defaults = {"episodes": 20, "steps": 30, "horizon": 3, "candidates": 64, "optim_steps": 3, "top_k": 8,
                     "init_std": 1.0, "one_finger": None, "warm_start": False, "drift": False,
                     "action_repeat": None}  # fmt: skip
    assert {k: push[k] for k in push_defaults} == push_defaults
    goals = vars(plan.make_parser().parse_args(["goals"]))
    goals_defaults = {"episodes": 20, "horizon": 3, "goal_steps": [1, 2, 3, 4, 5, 6], "budget": None, "beam": 16}
    assert {k: goals[k] for k in goals_defaults} == goals_defaults
    shared_defaults = {"run": None, "preset": "tiny", "planners": None, "dynamics": None, "gif": False, "seed": 0,
                       "device": "cpu", "data_root": None, "out": None}  # fmt: skip
    for args in (push, goals):
        assert {k: args[k] for k in shared_defaults} == shared_defaults


def test_plan_recipe_needs_a_task(capsys):
    assert "the following arguments are required: {push,goals}" in _parse_error(_plan_recipe(), [], capsys)


def test_plan_recipe_controls_trifinger_push(tmp_path):
    cmd = [sys.executable, str(PLAN), "push", "--preset", "tiny", "--episodes", "2", "--steps", "3",
           "--planners", "mppi", "cem", "random", "parked", "scripted", "--dynamics", "tokens", "slots",
           "--candidates", "8", "--action-repeat", "2", "--out", str(tmp_path)]  # fmt: skip
    env = {**os.environ, "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"}  # one thread: beside other jobs, two crawl
    res = preloaded.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=300, env=env)
    assert res.returncode == 0, res.stderr[-3000:]
    table = (tmp_path / "plan.md").read_text()
    for row in ("| mppi (tokens dynamics) |", "| cem (slots dynamics) |", "| random |", "| scripted expert"):
        assert row in table, row
    assert "2 episodes x 3 steps of 2 control periods" in table  # the real env held each action twice
    assert json.loads((tmp_path / "plan.json").read_text())["config"]["action_repeat"] == 2
    saved = json.loads((tmp_path / "plan.json").read_text())["results"]
    random, mppi = saved["random"], saved["mppi (slots dynamics)"]
    assert len(random["returns"]) == 2 and "actions_per_s" not in random and mppi["actions_per_s"] > 0
    # Push's reward is minus the cube-to-goal distance: the reported distance is its negation
    assert mppi["final_distance"][0] == pytest.approx(-mppi["final_reward"][0]) and mppi["final_distance"][0] > 0
    # the paired differences: per-episode distances minus random's (parked's), whose mean is the difference of means
    assert "| minus random, paired | minus parked, paired |" in table
    diff = mppi["final_distance_minus_random_ci"]
    assert diff[0] == pytest.approx(mppi["final_distance_ci"][0] - random["final_distance_ci"][0])
    assert diff[1] <= diff[0] <= diff[2] and "final_distance_minus_random_ci" not in random


def test_plan_recipe_warm_start_plans_cem_with_return_cem(tmp_path, monkeypatch):
    """``--warm-start --init-std S``: CEM is ReturnCEMPlanner with that std and a warm start (TorchRL's
    CEMPlanner has neither), MPPI gets both too, and the caption says so."""
    plan = _plan_recipe()
    made = []

    def recording(cls):
        class Recording(cls):
            def __init__(self, *args, **kwargs):
                made.append((cls.__name__, kwargs))
                super().__init__(*args, **kwargs)

        return Recording

    for cls in (ReturnCEMPlanner, ReturnMPPIPlanner):  # the classes the recipe's planner factory builds
        monkeypatch.setattr(planner_factory, cls.__name__, recording(cls))
    with torch.no_grad():
        plan.main(["push", "--episodes", "1", "--steps", "2", "--planners", "cem", "mppi", "--candidates", "4",
                   "--optim-steps", "1", "--top-k", "2", "--warm-start", "--init-std", "0.2", "--out",
                   str(tmp_path)])  # fmt: skip
    assert [name for name, _ in made] == ["ReturnCEMPlanner", "ReturnMPPIPlanner"]
    for _, kwargs in made:
        assert kwargs["init_std"] == 0.2 and kwargs["warm_start"] is True
    assert made[0][1]["top_k"] == 2
    assert "CEM (ReturnCEMPlanner) and MPPI warm-started, initial std 0.2" in (tmp_path / "plan.md").read_text()


def test_plan_recipe_one_finger_searches_fingertip_0_only(tmp_path, monkeypatch):
    """``--one-finger``: the planner (MPPI here; CEM gets the same env) searches a 3-d action
    (fingertip 0's target) of an imagined env that steps the full 9-d action, the real env reads
    the same 3-d actions, and the caption says so."""
    plan = _plan_recipe()
    searched = []

    class Recording(ReturnMPPIPlanner):
        def planning(self, tensordict):
            action = super().planning(tensordict)
            searched.append((tuple(self.env.action_spec.shape), tuple(self.env.base_env.action_spec.shape)))
            return action

    monkeypatch.setattr(planner_factory, "ReturnMPPIPlanner", Recording)
    with torch.no_grad():
        plan.main(["push", "--episodes", "1", "--steps", "2", "--planners", "mppi", "parked", "--candidates", "4",
                   "--optim-steps", "1", "--one-finger", "--out", str(tmp_path)])  # fmt: skip
    assert len(searched) >= 2 and set(searched) == {((3,), (9,))}  # every call searched 3 of the 9 dimensions
    text = (tmp_path / "plan.md").read_text()
    assert "| mppi (slots dynamics) |" in text
    assert "move fingertip 0 only (xyz), the others parked (--one-finger)" in text


@pytest.mark.slow
def test_plan_recipe_reaches_shapes_goals_and_reports_the_optimum(tmp_path):
    cmd = [sys.executable, str(PLAN), "goals", "--preset", "tiny", "--episodes", "2", "--goal-steps", "1", "2",
           "--beam", "2", "--horizon", "1", "--gif", "--out", str(tmp_path)]  # fmt: skip
    res = preloaded.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=300, env=dict(os.environ))
    assert res.returncode == 0, res.stderr[-3000:]
    saved = json.loads((tmp_path / "plan.json").read_text())
    assert saved["config"]["env"] == "shapes" and saved["config"]["task"] == "goals"
    for n in ("1", "2"):
        row = saved["results"][n]
        assert set(row) == {"optimum (BFS)", "beam search (tokens dynamics)", "random"}
        assert row["optimum (BFS)"]["success_rate"][0] == 1.0
        assert row["optimum (BFS)"]["steps"][0] <= int(n)
        assert len(row["random"]["successes"]) == 2
    assert "| 2 | " in (tmp_path / "plan.md").read_text()
    gif = Image.open(saved["gifs"][0])
    assert gif.n_frames >= 2  # one frame per step, then the last scene


def test_plan_recipe_refuses_planners_and_options_of_the_other_task(tmp_path, capsys):
    """Before the split, one parser took both tasks' options and refused the other task's planners
    ("Shapes goals take beam and random") and Push's --action-repeat on Shapes by hand; now each
    task's parser does not know them."""
    plan = _plan_recipe()
    out = ["--out", str(tmp_path)]
    err = _parse_error(plan, ["goals", "--planners", "cem", *out], capsys)
    assert "argument --planners: invalid choice: 'cem'" in err and "beam" in err and "random" in err
    err = _parse_error(plan, ["push", "--planners", "beam", *out], capsys)
    assert "argument --planners: invalid choice: 'beam'" in err and "scripted" in err
    assert "unrecognized arguments: --action-repeat 4" in _parse_error(plan, ["goals", "--action-repeat", "4", *out],
                                                                       capsys)  # fmt: skip
    assert "unrecognized arguments: --beam 2" in _parse_error(plan, ["push", "--beam", "2", *out], capsys)
    assert not list(tmp_path.iterdir())  # refused before anything ran
    with pytest.raises(SystemExit, match="--steps must be >= 1; got 0"):
        plan.main(["push", "--steps", "0", *out])
    with pytest.raises(SystemExit, match="--beam must be >= 1; got 0"):
        plan.main(["goals", "--beam", "0", *out])
    for budget in ("0", "-3"):  # 0 was the default budget in disguise, -3 ran no step at all
        with pytest.raises(SystemExit, match=f"--budget must be >= 1; got {budget}"):
            plan.main(["goals", "--budget", budget, *out])
    with pytest.raises(SystemExit, match=r"--goal-steps must be >= 1; got \[0, 2\]"):
        plan.main(["goals", "--goal-steps", "0", "2", *out])


def test_plan_recipe_refuses_a_run_of_the_other_task_and_another_action_repeat(tmp_path, monkeypatch):
    plan = _plan_recipe()
    cfgs = {"push": {"env": {"name": "trifinger_push", "action_repeat": 4}}, "shapes": {"env": {"name": "shapes"}}}
    monkeypatch.setattr(plan, "load_run", lambda run, *args, **kwargs: (None, None, cfgs[Path(run).name]))
    push_run, shapes_run = tmp_path / "push", tmp_path / "shapes"
    with pytest.raises(
        SystemExit, match=r"plan.py push needs a trifinger_push run; .*shapes trained on shapes \(plan.py goals"
    ):
        plan.main(["push", "--run", str(shapes_run)])
    with pytest.raises(
        SystemExit, match=r"plan.py goals needs a shapes run; .*push trained on trifinger_push \(plan.py push"
    ):
        plan.main(["goals", "--run", str(push_run)])
    with pytest.raises(SystemExit, match=r"--action-repeat 2 but .*push trained on data with env.action_repeat=4"):
        plan.main(["push", "--run", str(push_run), "--action-repeat", "2"])
    with pytest.raises(SystemExit, match="--init-std must be a finite number > 0; got 0.0"):
        plan.main(["push", "--init-std", "0"])
    with pytest.raises(SystemExit, match="--init-std must be a finite number > 0; got inf"):
        plan.main(["push", "--run", str(push_run), "--init-std", "inf"])  # before the run is loaded


def test_plan_recipe_never_writes_among_a_runs_files_nor_over_an_earlier_report(tmp_path, monkeypatch):
    plan = _plan_recipe()
    monkeypatch.setattr(plan, "load_run", lambda *a, **k: pytest.fail("the refusal comes before the run is loaded"))
    run = tmp_path / "run"
    run.mkdir()
    (run / "checkpoint.pt").write_bytes(b"")
    with pytest.raises(SystemExit, match="--init-std must be a finite number > 0; got inf"):
        plan.main(["push", "--run", str(run), "--init-std", "inf"])
    with pytest.raises(SystemExit, match=r"--goal-steps must be >= 1; got \[0\]"):
        plan.main(["goals", "--run", str(run), "--goal-steps", "0"])
    with pytest.raises(SystemExit, match=r"--out .*run holds a run or an exported model \(checkpoint\.pt\)"):
        plan.main(["goals", "--run", str(run), "--out", str(run)])
    (run / "plans").mkdir()
    (run / "plans" / "plan.md").write_text("an earlier report")
    with pytest.raises(SystemExit, match=r"plans already holds a report \(plan\.md\): pass --overwrite"):
        plan.main(["goals", "--run", str(run)])  # the default report folder: RUN/plans
    assert (run / "plans" / "plan.md").read_text() == "an earlier report"
