"""TriFinger's public simulation API: ``get_state`` / ``set_state``, ``simulate``, ``frame``,
``reward``, ``targets_from_action`` and ``push_goal_frame``, each against a known answer."""

from __future__ import annotations

import numpy as np
import pytest

from torchrl_compas.envs.trifinger import DEFAULT_GOAL, STATE_KEYS, SUBSTEPS, TriFingerEnv, push_goal_frame

SIZE = 16  # the smallest frame TriFinger renders (check_image_size): fast


def _env(**kwargs) -> TriFingerEnv:
    env = TriFingerEnv("push", image_size=SIZE, labels=False, action_repeat=2, **kwargs)
    env.reset(seed=4)
    rng = np.random.default_rng(4)
    for _ in range(3):  # leave the reset: the fingertips moving, the solver warm
        env.step(rng.uniform(-1, 1, 9))
    return env


def test_get_state_holds_copies_of_the_whole_simulation_state():
    env = _env()
    state = env.get_state()
    assert tuple(state) == STATE_KEYS
    assert state["qpos"].shape == (16,) and state["qvel"].shape == (15,) and state["ctrl"].shape == (9,)
    assert state["act"].shape == (0,) and state["qacc_warmstart"].shape == (15,) and state["time"].shape == (1,)
    assert state["time"][0] == pytest.approx(3 * 2 * 0.04)  # three steps of two control periods
    before = {k: v.copy() for k, v in state.items()}
    env.simulate(np.zeros(9))
    assert all(np.array_equal(state[k], before[k]) for k in STATE_KEYS)  # copies: stepping leaves them alone


def test_a_restored_state_simulates_bitwise_as_the_first_time_and_renders_the_same_frames():
    env = _env()
    actions = np.random.default_rng(0).uniform(-1, 1, (3, 9))
    state = env.get_state()
    runs = []
    for _ in range(2):
        env.set_state(state)
        runs.append([(env.simulate(a), env.frame(), env.get_state()["qpos"]) for a in actions])
        env.simulate(np.ones(9))  # move elsewhere (and warm the solver elsewhere) before restoring
    for (r0, f0, q0), (r1, f1, q1) in zip(*runs, strict=True):
        assert r0 == r1 and np.array_equal(f0, f1) and np.array_equal(q0, q1)
    assert len({r for r, _, _ in runs[0]}) == 3  # the actions did move the scene: the test could fail


def test_set_state_into_another_env_continues_the_first_ones_episode():
    env, other = _env(), TriFingerEnv("push", image_size=SIZE, labels=False, action_repeat=2)
    other.reset(seed=99)
    other.set_state(env.get_state())
    assert other.reward() == env.reward()
    action = np.full(9, 0.3)
    assert other.simulate(action) == env.simulate(action)
    assert np.array_equal(other.get_state()["qpos"], env.get_state()["qpos"])
    assert np.array_equal(other.frame(), env.frame())


def test_frame_after_a_step_shows_the_last_substeps_start_and_after_set_state_the_state_itself():
    """MuJoCo's ``mj_step`` computes the positions before it integrates: a frame right after a
    step (the observations' too) is drawn from the last substep's start, 4 ms behind ``qpos``;
    ``set_state`` recomputes them from the restored ``qpos``."""
    env = _env()
    after_step = env.frame()
    env.set_state(env.get_state())
    after_restore = env.frame()
    assert not np.array_equal(after_step, after_restore)  # the fingertips were moving
    other = TriFingerEnv("push", image_size=SIZE, labels=False)
    other.reset(seed=1)
    other.set_state(env.get_state())
    assert np.array_equal(other.frame(), after_restore)


def test_simulate_is_step_without_the_observation():
    stepped, simulated = _env(), _env()
    action = np.random.default_rng(1).uniform(-1, 1, 9).astype(np.float32)
    t0 = stepped.get_state()["time"][0]
    obs, reward, terminated, truncated, _ = stepped.step(action)
    assert simulated.simulate(action) == reward and not (terminated or truncated)
    assert np.array_equal(simulated.get_state()["qpos"], stepped.get_state()["qpos"])
    assert np.array_equal(simulated.data.ctrl, simulated.targets_from_action(action))
    assert simulated.get_state()["time"][0] == pytest.approx(t0 + SUBSTEPS * 2 * simulated.model.opt.timestep)
    assert np.array_equal(simulated.frame(), obs["pixels"])
    assert simulated.frame().dtype == np.uint8 and simulated.frame().shape == (3, SIZE, SIZE)
    assert reward == simulated.reward() == pytest.approx(-np.linalg.norm(obs["object_poses"][0, :2] - DEFAULT_GOAL))


def test_targets_from_action_maps_the_action_box_onto_the_targets_box_and_back():
    env = _env()
    low, high = env.target_bounds
    assert np.array_equal(env.targets_from_action(-np.ones(9)), low)
    assert np.array_equal(env.targets_from_action(np.ones(9)), high)
    assert np.array_equal(env.targets_from_action(np.full(9, 5.0)), high)  # clipped to [-1, 1]
    action = np.linspace(-0.9, 0.9, 9)
    assert np.allclose(env.action_of_targets(env.targets_from_action(action)), action, atol=1e-12)
    env.simulate(action)
    assert np.allclose(env.action_of_targets(), action, atol=1e-12)  # default: the current targets


def test_set_state_names_what_is_missing_or_of_the_wrong_shape():
    env, stack = _env(), TriFingerEnv("stack", image_size=SIZE, labels=False)
    state = env.get_state()
    with pytest.raises(KeyError, match=r"\['qacc_warmstart'\] missing"):
        env.set_state({k: v for k, v in state.items() if k != "qacc_warmstart"})
    with pytest.raises(ValueError, match=r"qpos must have shape \(23,\) \(TriFinger stack\); got \(16,\)"):
        stack.set_state(state)
    with pytest.raises(ValueError, match=r"index must lie in \[0, 1\)"):
        env.place_cube((0.0, 0.0), index=1)


def test_push_goal_frame_shows_the_reset_scene_with_the_cube_on_the_goal():
    goal = push_goal_frame(SIZE)
    assert goal.dtype == np.uint8 and goal.shape == (3, SIZE, SIZE)
    env = TriFingerEnv("push", image_size=SIZE, labels=False)
    reset, _ = env.reset(seed=0)
    assert not np.array_equal(goal, reset["pixels"])  # the cube moved
    fingers = env.fingertip_positions()
    env.place_cube(DEFAULT_GOAL)
    assert np.array_equal(env.frame(), goal)
    assert env.reward() == 0.0 and np.array_equal(env.object_poses()[0, :2], DEFAULT_GOAL)
    assert np.array_equal(env.fingertip_positions(), fingers)  # only the cube moved
    qpos = env.get_state()["qpos"]
    assert any(np.array_equal(qpos[i : i + 2], DEFAULT_GOAL) for i in range(len(qpos) - 1))  # the saved state too
    assert not np.array_equal(push_goal_frame(SIZE, goal=(-0.08, -0.06)), goal)


def test_arms_are_drawn_and_labelled_as_their_fingertips_and_leave_the_physics_alone():
    """``arms=True``: the same actions give bit-identical simulation states (the arms are drawn
    tendons without stiffness), every fingertip's label covers several times the pixels it does
    without (its arm), and the cubes' labels lose at most what the arms hide."""
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (4, 9))
    plain, armed = (TriFingerEnv("stack", image_size=64, arms=a) for a in (False, True))
    (p_obs, _), (a_obs, _) = plain.reset(seed=3), armed.reset(seed=3)
    for action in actions:
        p_obs, *_ = plain.step(action)
        a_obs, *_ = armed.step(action)
        assert all(np.array_equal(plain.get_state()[k], armed.get_state()[k]) for k in STATE_KEYS)
    p_counts = np.bincount(p_obs["labels"].ravel(), minlength=6)
    a_counts = np.bincount(a_obs["labels"].ravel(), minlength=6)
    assert (a_counts[1:4] >= 3 * p_counts[1:4]).all(), (p_counts, a_counts)  # fingertip + arm
    assert (a_counts[4:] <= p_counts[4:]).all()  # an arm can only hide a cube
    assert not np.array_equal(p_obs["pixels"], a_obs["pixels"])
    assert plain.model.ntendon == 0 and armed.model.ntendon == 3
