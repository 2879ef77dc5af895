from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from torchrl_compas.envs import make_env
from torchrl_compas.envs.pong import PONG_COLORS, pong_labels
from torchrl_compas.envs.shapes import COLORS, Shapes2DEnv
from torchrl_compas.envs.trifinger import ARENA_RADIUS, CUBE_HALF, CUBE_RGBA, FINGER_RGBA, TriFingerEnv
from torchrl_compas.envs.trifinger_expert import PushExpert

pytest.importorskip("ale_py")
pytest.importorskip("mujoco")


@pytest.mark.parametrize("name", ["pong", "trifinger_push", "trifinger_stack", "shapes"])
def test_check_env_specs_and_pixels(name):
    env = make_env(name, seed=0)
    check_env_specs(env)
    td = env.reset()
    size = 96 if name.startswith("trifinger") else 64
    assert td["pixels"].shape == (3, size, size) and td["pixels"].dtype == torch.uint8
    env.close()


def test_unknown_env_name():
    with pytest.raises(ValueError, match=r"Unknown env 'pacman'; expected one of \('pong'"):
        make_env("pacman")


@pytest.mark.parametrize("name", ["pong", "trifinger_push", "shapes"])
def test_same_seed_same_frames(name):
    frames = []
    for _ in range(2):
        env = make_env(name, seed=3)
        torch.manual_seed(0)  # the random actions of the rollout
        frames.append(env.rollout(5)["next", "pixels"])
        env.close()
    assert torch.equal(frames[0], frames[1])


def test_pong_pixels_equal_slicing_plus_interpolate():
    env = make_env("pong", seed=0)
    td = env.reset()
    for _ in range(5):
        td = env.rand_step(td)
        raw = torch.from_numpy(env._env.unwrapped.ale.getScreenRGB())  # [210, 160, 3]
        x = raw[35:190].permute(2, 0, 1)[None].float()
        ref = F.interpolate(x, size=(64, 64), mode="bicubic", align_corners=False, antialias=True)
        ref = ref.round().clamp(0, 255).to(torch.uint8)[0]
        assert torch.equal(td["next", "pixels"], ref)
        td = td["next"]
    assert env._env.unwrapped._frameskip == 8
    assert env._env.unwrapped.ale.getFloat("repeat_action_probability") == 0.0


def test_pong_bad_options():
    with pytest.raises(ValueError, match="image_size must be a positive multiple of 4.*got 50"):
        make_env("pong", image_size=50)


# ------------------------------------------------------------------------------------ shapes
def test_shapes_moves_and_blocking():
    env = Shapes2DEnv(seed=0)
    pos = torch.tensor([[0, 0], [0, 1], [2, 2], [4, 4], [3, 0]])
    assert torch.equal(env.move(pos, 0 * 4 + 0), pos)  # object 0 up: wall
    assert torch.equal(env.move(pos, 0 * 4 + 1), pos)  # object 0 right: object 1 is there
    down = env.move(pos, 0 * 4 + 2)
    assert down[0].tolist() == [1, 0] and torch.equal(down[1:], pos[1:])
    assert env.move(pos, 2 * 4 + 3)[2].tolist() == [2, 1]  # object 2 left
    assert torch.equal(env.move(pos, 3 * 4 + 1), pos)  # object 3 right: wall


def test_shapes_render_marks_each_object_in_its_cell():
    env = Shapes2DEnv(seed=0)
    pos = torch.tensor([[0, 0], [1, 3], [2, 2], [4, 4], [3, 0]])
    img = env.render_positions(pos)
    c, o = env.cell, env.offset
    for i, (r, col) in enumerate(pos.tolist()):
        patch = img[:, o + r * c : o + (r + 1) * c, o + col * c : o + (col + 1) * c].reshape(3, -1)
        lit = (patch > 0).any(0)
        assert lit.sum() > c  # a visible shape
        assert (patch[:, lit] == COLORS[i][:, None]).all()
    assert (img.reshape(3, -1) > 0).any(0).sum() == sum(env._masks[i].sum() for i in range(5))


def test_shapes_step_applies_the_action():
    env = Shapes2DEnv(seed=1)
    td = env.reset()
    before = td["positions"].clone()
    obj = 2
    for direction in range(4):
        action = torch.zeros(20, dtype=torch.bool)
        action[obj * 4 + direction] = True
        td["action"] = action
        out = env.step(td)["next"]
        assert torch.equal(out["positions"], env.move(before, obj * 4 + direction))
        assert torch.equal(out["pixels"], env.render_positions(out["positions"]))
        before = out["positions"]
        td = out


# --------------------------------------------------------------------------------- trifinger
def _scripted(env, targets, steps):
    obs = None
    for _ in range(steps):
        obs, *_ = env.step(np.asarray(targets, dtype=np.float32))
    return obs


def _to_action(env, xyz):
    return env.action_of_targets(np.asarray(xyz, dtype=np.float64).reshape(9))


def test_trifinger_push_moves_the_cube():
    env = TriFingerEnv("push", fixed_reset=True)
    obs, _ = env.reset(seed=0)
    cube = obs["object_poses"][0, :3].astype(np.float64)
    far = [[0.13, 0.0, 0.1], [-0.13, 0.05, 0.1], [-0.13, -0.05, 0.1]]
    # finger 0 goes behind the cube (away from the centre), low, then pushes through it
    direction = -cube[:2] / (np.linalg.norm(cube[:2]) + 1e-9)
    start = cube[:2] - direction * 0.08
    behind = [[*start, 0.03], *far[1:]]
    _scripted(env, _to_action(env, [[*start, 0.12], *far[1:]]), 15)
    _scripted(env, _to_action(env, behind), 15)
    through = [[*(cube[:2] + direction * 0.06), 0.03], *far[1:]]
    obs = _scripted(env, _to_action(env, through), 25)
    moved = np.linalg.norm(obs["object_poses"][0, :2] - cube[:2])
    assert moved > 0.03, moved


def test_trifinger_push_knocks_a_stacked_cube_down():
    env = TriFingerEnv("stack", fixed_reset=True, stack_probability=1.0)
    obs, _ = env.reset(seed=0)
    top = obs["object_poses"][1, :3].astype(np.float64)
    assert top[2] > 2.5 * CUBE_HALF  # starts stacked
    rest = _scripted(env, np.zeros(9), 1)  # let it settle a step with fingers parked away
    far = [[-0.13, 0.05, 0.15], [-0.13, -0.05, 0.15]]
    side = top[:2] + np.array([0.09, 0.0])
    _scripted(env, _to_action(env, [[*side, 0.15], *far]), 15)
    _scripted(env, _to_action(env, [[*side, top[2]], *far]), 15)
    obs = _scripted(env, _to_action(env, [[*(top[:2] - np.array([0.08, 0.0])), top[2]], *far]), 30)
    assert obs["object_poses"][1, 2] < 1.5 * CUBE_HALF, obs["object_poses"]
    assert rest is not None


def test_trifinger_labels_mark_each_visible_object():
    env = TriFingerEnv("stack", fixed_reset=True, stack_probability=0.0)
    obs, _ = env.reset(seed=0)
    labels, rgb = obs["labels"], obs["pixels"].astype(np.float64)
    assert set(np.unique(labels)) == {0, 1, 2, 3, 4, 5}
    for label, rgba in enumerate(FINGER_RGBA + CUBE_RGBA, start=1):
        colour = np.array([float(v) for v in rgba.split()[:3]]) * 255
        mean = rgb[:, labels == label].mean(axis=1)
        # shaded, but the object's dominant channels stay dominant
        assert np.argmax(mean) == np.argmax(colour), (label, mean, colour)
        assert (labels == label).sum() >= 4


def test_trifinger_rewards_and_bad_options():
    env = TriFingerEnv("push", fixed_reset=True, goal=(0.0, 0.0))
    obs, _ = env.reset(seed=0)
    _, reward, *_ = env.step(np.zeros(9, dtype=np.float32))
    assert reward == pytest.approx(-np.linalg.norm(env.object_poses()[0, :2]), abs=1e-6)
    stack = TriFingerEnv("stack", fixed_reset=True, stack_probability=1.0)
    stack.reset(seed=0)
    _, reward, *_ = stack.step(_to_action(stack, [[0.13, 0, 0.15], [-0.13, 0.05, 0.15], [-0.13, -0.05, 0.15]]))
    assert reward == pytest.approx(2 * CUBE_HALF, abs=0.01)
    with pytest.raises(ValueError, match=r"Unknown TriFinger task 'pull'"):
        TriFingerEnv("pull")
    with pytest.raises(ValueError, match=r"action_mode must be 'absolute' or 'delta'"):
        TriFingerEnv("push", action_mode="relative")


def test_trifinger_fixed_reset_and_delta_mode():
    a, _ = TriFingerEnv("push", fixed_reset=True).reset(seed=1)
    b, _ = TriFingerEnv("push", fixed_reset=True).reset(seed=2)
    assert np.array_equal(a["pixels"], b["pixels"])
    c, _ = TriFingerEnv("push").reset(seed=1)
    d, _ = TriFingerEnv("push").reset(seed=2)
    assert not np.array_equal(c["pixels"], d["pixels"])
    env = TriFingerEnv("push", action_mode="delta", delta_scale=0.01, fixed_reset=True)
    env.reset(seed=0)
    before = env.data.ctrl.copy()
    env.step(np.ones(9, dtype=np.float32))
    assert np.allclose(env.data.ctrl, np.minimum(before + 0.01, env.target_bounds[1]))


def test_trifinger_action_repeat_holds_the_targets_for_that_many_control_periods():
    """One step at ``action_repeat=4`` is four steps of the same action at 1 (bitwise), and a
    fingertip closes most of its gap to the target in it (about 36% per period)."""
    one, four = TriFingerEnv("push", image_size=32), TriFingerEnv("push", image_size=32, action_repeat=4)
    start, _ = one.reset(seed=3)
    four.reset(seed=3)
    action = np.random.default_rng(0).uniform(-1, 1, 9).astype(np.float32)
    for _ in range(4):
        obs_one, reward_one, *_ = one.step(action)
    obs_four, reward_four, *_ = four.step(action)
    assert np.array_equal(one.data.qpos, four.data.qpos) and reward_one == reward_four
    assert np.array_equal(obs_one["pixels"], obs_four["pixels"])
    target = four.targets_from_action(action).reshape(3, 3)
    gap0 = np.linalg.norm(start["fingertip_positions"] - target, axis=-1)
    gap4 = np.linalg.norm(obs_four["fingertip_positions"] - target, axis=-1)
    assert (gap4 < 0.3 * gap0).all(), (gap0, gap4)
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="action_repeat must be an int >= 1"):
            TriFingerEnv("push", action_repeat=bad)


def test_trifinger_cube_pressed_by_an_expert_mix_stays_on_the_floor_and_inside_the_walls():
    """The scripted expert with half its actions random, at 4 periods per action: with the
    old 1 cm floor this episode (env seed 29, action seed 29) pressed the cube into the floor by
    step 40 (centre 1.8 cm above it instead of 3.25); the 10 cm slab holds it."""
    expert, rng = PushExpert(), np.random.default_rng(29)
    env = TriFingerEnv("push", image_size=32, labels=False, action_repeat=4)
    obs, _ = env.reset(seed=29)
    lowest, widest = np.inf, 0.0
    for _ in range(50):
        if rng.random() < 0.5:
            action = rng.uniform(-1, 1, 9)
        else:
            state = TensorDict({k: torch.from_numpy(np.asarray(obs[k])) for k in expert.in_keys})
            action = expert(state)["action"].numpy()
        obs, *_ = env.step(action)
        pose = obs["object_poses"][0, :3]
        lowest, widest = min(lowest, pose[2]), max(widest, np.linalg.norm(pose[:2]))
    assert lowest > CUBE_HALF - 0.005 and widest < ARENA_RADIUS, (lowest, widest)


def test_shapes_with_fewer_objects():
    env = Shapes2DEnv(20, num_objects=3, seed=0)
    td = env.reset()
    assert td["positions"].shape == (3, 2) and env.action_spec.shape == (12,)
    colours = {tuple(c) for c in td["pixels"].flatten(1).T.tolist()} - {(0, 0, 0)}
    assert colours == {tuple(c) for c in COLORS[:3].tolist()}  # the first three objects only
    rollout = env.rollout(20)
    moved = (rollout["next", "positions"] != rollout["positions"]).any(-1).sum(-1)
    assert int(moved.max()) <= 1  # one object per step at most
    with pytest.raises(ValueError, match=r"num_objects must be an int in \[1, 5\]; got 0"):
        Shapes2DEnv(20, num_objects=0)


def test_shapes_reads_float_actions_by_their_argmax():
    """A float action that is not 0/1 picks its largest entry (before, a cast to uint8 made
    [0.3, 0.6, ...] all zeros, i.e. action 0)."""
    env = Shapes2DEnv(seed=1)
    td = env.reset()
    before = td["positions"].clone()
    scores = torch.full((20,), 0.1)
    scores[9] = 0.6  # object 2, direction 1
    td["action"] = scores
    assert torch.equal(env.step(td)["next", "positions"], env.move(before, 9))


def test_shapes_labels_mark_each_objects_shape_pixels():
    env = Shapes2DEnv(image_size=20, seed=0)
    td = env.reset()
    labels, pixels = td["labels"], td["pixels"]
    assert labels.dtype == torch.uint8 and labels.shape == (20, 20)
    assert torch.equal(labels > 0, (pixels > 0).any(0))  # every lit pixel, and only those, is an object
    for i, (r, c) in enumerate(td["positions"].tolist()):
        cell = labels[r * 4 : (r + 1) * 4, c * 4 : (c + 1) * 4]
        assert i + 1 in cell and set(cell.unique().tolist()) <= {0, i + 1}  # object i, nothing else
        assert (pixels[:, r * 4 : (r + 1) * 4, c * 4 : (c + 1) * 4][:, cell == i + 1] == COLORS[i][:, None]).all()
    batched = env.render_labels(torch.stack([td["positions"], td["positions"].flip(0)]))
    assert batched.shape == (2, 20, 20) and torch.equal(batched[0], labels)


def test_pong_labels_find_the_paddles_and_the_ball_by_colour():
    frame = torch.zeros(210, 160, 3, dtype=torch.uint8)
    frame[:] = torch.tensor([144, 72, 17], dtype=torch.uint8)  # the field
    frame[80:96, 16:20] = PONG_COLORS[0]  # opponent paddle (left)
    frame[120:136, 140:144] = PONG_COLORS[1]  # agent paddle (right)
    frame[100:104, 78:80] = PONG_COLORS[2]  # ball
    frame[10:20, 78:80] = PONG_COLORS[2]  # white in the score rows, cropped away
    labels = pong_labels(frame, 64)
    assert labels.shape == (64, 64) and labels.unique().tolist() == [0, 1, 2, 3]
    cols = {i: torch.nonzero(labels == i)[:, 1].float().mean() for i in (1, 2, 3)}
    assert cols[1] < cols[3] < cols[2]  # left paddle, ball, right paddle
    assert int((labels == 3).sum()) <= 4  # the ball stays small


def test_pong_env_writes_labels_with_its_pixels():
    env = make_env("pong", 64, seed=0)
    td = env.rollout(30)
    assert td["labels"].shape == (30, 64, 64) and td["labels"].dtype == torch.uint8
    assert int(td["labels"].max()) <= 3
    seen = [(td["labels"][10:] == i).any(-1).any(-1) for i in (1, 2, 3)]
    assert bool(seen[0].all()) and bool(seen[2].all())  # past the reset frames: the opponent and the ball
    assert seen[1].float().mean() > 0.5  # the agent's paddle, but when random actions push it off the field
