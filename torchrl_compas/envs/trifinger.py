"""TriFinger Push / Stack: our own MuJoCo stand-ins for CausalWorld's tasks (docs/design.md, "Environments").

A round walled arena, 6.5 cm cubes (Push: one; Stack: two, often starting stacked) and three
position-controlled fingertips, seen by a fixed camera at 96x96. With ``arms=True`` each
fingertip hangs from a drawn arm, a rod from a fixed mount above the rim (one every 120 degrees,
as TriFinger's fingers are mounted) to the fingertip: the robot then fills the frame as
CausalWorld's fingers do, instead of three dots of about one 4x4-pixel cell at 64 px. The arms
are drawn only (MuJoCo tendons without stiffness): the physics is the same. Only ``mujoco`` is needed;
rendering is offscreen (``torchrl_compas`` sets ``MUJOCO_GL=egl`` unless already set; the renderer
switches to EGL when mujoco was imported first).

Labels of the per-pixel object map: 0 background (floor, rim), 1-3 fingertips (with their arms),
4.. cubes.

Besides the gymnasium API, :class:`TriFingerEnv` lets experiments use it as a perfect model:
:meth:`~TriFingerEnv.get_state` / :meth:`~TriFingerEnv.set_state` save and restore the
simulation exactly, :meth:`~TriFingerEnv.simulate` steps it as ``step`` does without rendering,
and :meth:`~TriFingerEnv.frame` renders the current state. :func:`push_goal_frame` is the Push
frame with the cube at the goal.
"""

from __future__ import annotations

import os
from typing import Any, Literal

import numpy as np
from torchrl.envs import GymEnv

from torchrl_compas.envs.init_flag import InitFlag
from torchrl_compas.envs.sizes import check_image_size

try:  # noqa: SIM105
    import gymnasium as gym
except ImportError:  # pragma: no cover - the mujoco extra brings gymnasium
    gym = None

TASKS = ("push", "stack")
ARENA_RADIUS = 0.19
WALL_HALF = 0.05
CUBE_HALF = 0.0325
FINGER_RADIUS = 0.02
FINGER_XY = 0.14
FINGER_Z = (FINGER_RADIUS, 0.16)
CONTROL_DT = 0.04
SUBSTEPS = 10
FINGER_RGBA = ("0.9 0.15 0.15 1", "0.15 0.75 0.2 1", "0.15 0.35 0.95 1")
CUBE_RGBA = ("1.0 0.85 0.1 1", "0.85 0.2 0.85 1")
DEFAULT_GOAL = (0.08, 0.06)
ARM_MOUNT_RADIUS = 0.26
ARM_MOUNT_Z = 0.30
ARM_WIDTH = 0.013
STATE_KEYS = ("time", "qpos", "qvel", "act", "ctrl", "qacc_warmstart")
"""The arrays of :meth:`TriFingerEnv.get_state`."""


def _scene_xml(n_cubes: int, wall_segments: int = 24, arms: bool = False) -> str:
    """MJCF of the arena, ``n_cubes`` free cubes and three slide-jointed fingertips (``arms``:
    each drawn hanging from its mount, a tendon of the fingertip's colour).

    The invisible walls and the slab under the (visible, thin) floor are 10 cm thick, their inner
    faces where the arena's are: a cube that a fingertip presses or hits hard cannot be squeezed
    through them, as it was through a 1 cm floor in about 1% of random-policy episodes (and far
    more often under a pushing policy)."""
    walls, rim = [], []
    for i in range(wall_segments):
        a = 2 * np.pi * i / wall_segments
        wx, wy = (ARENA_RADIUS + WALL_HALF) * np.cos(a), (ARENA_RADIUS + WALL_HALF) * np.sin(a)
        wall_len = (ARENA_RADIUS + 2 * WALL_HALF) * np.tan(np.pi / wall_segments) + 0.002
        x, y = (ARENA_RADIUS + 0.01) * np.cos(a), (ARENA_RADIUS + 0.01) * np.sin(a)
        half_len = (ARENA_RADIUS + 0.01) * np.tan(np.pi / wall_segments) + 0.002
        deg = np.degrees(a)
        walls.append(
            f'<geom name="wall{i}" type="box" size="{WALL_HALF} {wall_len:.4f} 0.2" pos="{wx:.4f} {wy:.4f} 0.2" '
            f'euler="0 0 {deg:.2f}" rgba="0 0 0 0" group="3"/>'
        )
        rim.append(
            f'<geom name="rim{i}" type="box" size="0.008 {half_len:.4f} 0.012" pos="{x:.4f} {y:.4f} 0.012" '
            f'euler="0 0 {deg:.2f}" rgba="0.55 0.55 0.6 1" contype="0" conaffinity="0"/>'
        )
    cubes = "\n".join(
        f'''<body name="cube{i}" pos="0 0 {CUBE_HALF}">
          <freejoint name="cube{i}"/>
          <geom name="cube{i}" type="box" size="{CUBE_HALF} {CUBE_HALF} {CUBE_HALF}" mass="0.08"
                rgba="{CUBE_RGBA[i]}" friction="0.8 0.005 0.0001"/>
        </body>'''
        for i in range(n_cubes)
    )
    lo, hi = -FINGER_XY, FINGER_XY
    fingers, actuators = [], []
    for i in range(3):
        fingers.append(
            f'''<body name="finger{i}" pos="0 0 0" gravcomp="1">
          <joint name="finger{i}_x" type="slide" axis="1 0 0" range="{lo} {hi}" damping="2"/>
          <joint name="finger{i}_y" type="slide" axis="0 1 0" range="{lo} {hi}" damping="2"/>
          <joint name="finger{i}_z" type="slide" axis="0 0 1" range="{FINGER_Z[0]} {FINGER_Z[1]}" damping="2"/>
          <geom name="finger{i}" type="sphere" size="{FINGER_RADIUS}" mass="0.05" rgba="{FINGER_RGBA[i]}"
                friction="1.0 0.005 0.0001"/>
          {f'<site name="tip{i}" pos="0 0 0" size="0.005" rgba="0 0 0 0"/>' if arms else ""}
        </body>'''
        )
        for axis, (a, b) in (("x", (lo, hi)), ("y", (lo, hi)), ("z", FINGER_Z)):
            actuators.append(
                f'<position name="finger{i}_{axis}" joint="finger{i}_{axis}" kp="60" kv="4" ctrlrange="{a} {b}"/>'
            )
    mounts, tendons = "", ""
    if arms:
        angles = [np.deg2rad(90 + 120 * i) for i in range(3)]
        mounts = "".join(
            f'<site name="mount{i}" pos="{ARM_MOUNT_RADIUS * np.cos(a):.4f} {ARM_MOUNT_RADIUS * np.sin(a):.4f} '
            f'{ARM_MOUNT_Z}" size="0.005" rgba="0 0 0 0"/>'
            for i, a in enumerate(angles)
        )
        arm = '<spatial name="arm{0}" width="{1}" rgba="{2}"><site site="mount{0}"/><site site="tip{0}"/></spatial>'
        tendons = "<tendon>" + "".join(arm.format(i, ARM_WIDTH, FINGER_RGBA[i]) for i in range(3)) + "</tendon>"
    return f"""
<mujoco model="trifinger_{n_cubes}">
  <compiler angle="degree"/>
  <option timestep="{CONTROL_DT / SUBSTEPS}" integrator="implicitfast"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="256" offheight="256"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.6 0.6 0.6" specular="0 0 0"/>
  </visual>
  <worldbody>
    <camera name="main" pos="0 -0.36 0.55" xyaxes="1 0 0 0 0.8 0.6" fovy="48"/>
    <geom name="floor" type="cylinder" size="{ARENA_RADIUS + 0.02} 0.005" pos="0 0 -0.005" rgba="0.3 0.3 0.32 1"
          contype="0" conaffinity="0"/>
    <geom name="slab" type="box" size="0.35 0.35 {WALL_HALF}" pos="0 0 {-WALL_HALF}" rgba="0 0 0 0" group="3"/>
    <geom name="ceiling" type="box" size="0.3 0.3 0.01" pos="0 0 0.4" rgba="0 0 0 0" group="3"/>
    {"".join(walls)}
    {"".join(rim)}
    {cubes}
    {"".join(fingers)}
    {mounts}
  </worldbody>
  {tendons}
  <actuator>
    {"".join(actuators)}
  </actuator>
</mujoco>
"""


_GymBase = gym.Env if gym is not None else object


class TriFingerEnv(_GymBase):
    """Gymnasium env for TriFinger Push (``task="push"``) or Stack (``task="stack"``).

    Observation (a dict): ``pixels uint8 [3, S, S]``, ``labels uint8 [S, S]`` (0 background,
    1-3 fingertips, 4.. cubes), ``object_poses float32 [C, 7]`` (position, quaternion wxyz),
    ``fingertip_positions float32 [3, 3]``. Action: 9-d in ``[-1, 1]``, the three fingertips'
    absolute (x, y, z) targets (``action_mode="delta"``: offsets of at most ``delta_scale``
    metres from the current targets). One step holds the targets for ``action_repeat`` control
    periods of 0.04 s (default 1, CausalWorld's 0.04 s). Reward: Push, minus the cube-to-goal
    distance in the plane; Stack, the height of the highest cube's centre above resting height.
    Episodes never terminate; cap them with ``max_episode_steps`` or TorchRL's ``StepCounter``.

    Args:
        task: ``"push"`` or ``"stack"``.
        image_size: camera resolution (96 for the paper splits).
        action_mode: ``"absolute"`` or ``"delta"``.
        delta_scale: largest per-step target change in delta mode (metres).
        fixed_reset: always start from the same scene (CausalWorld's data does).
        stack_probability: Stack only, chance that the second cube starts on the first.
        goal: Push only, the cube's goal ``(x, y)``.
        labels: render the label map (a second render pass).
        action_repeat: control periods of 0.04 s per step (a frame skip). A fingertip closes about
            36% of the way to its target in one period and about 83% in four, so at 4 one step's
            push moves the cube a few centimetres (a pixel or more at 32 px) instead of about one.
        arms: draw each fingertip's arm (see the module docstring; labelled as its fingertip).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(1 / CONTROL_DT)}

    def __init__(
        self,
        task: Literal["push", "stack"] = "push",
        image_size: int = 96,
        action_mode: Literal["absolute", "delta"] = "absolute",
        delta_scale: float = 0.02,
        fixed_reset: bool = False,
        stack_probability: float = 0.5,
        goal: tuple[float, float] = DEFAULT_GOAL,
        labels: bool = True,
        render_mode: str | None = "rgb_array",
        action_repeat: int = 1,
        arms: bool = False,
    ) -> None:
        if task not in TASKS:
            raise ValueError(f"Unknown TriFinger task {task!r}; expected one of {TASKS}.")
        if action_mode not in ("absolute", "delta"):
            raise ValueError(f"action_mode must be 'absolute' or 'delta'; got {action_mode!r}.")
        check_image_size(f"trifinger_{task}", image_size)
        if not isinstance(action_repeat, (int, np.integer)) or isinstance(action_repeat, bool) or action_repeat < 1:
            raise ValueError(f"action_repeat must be an int >= 1 (control periods per step); got {action_repeat!r}.")
        import mujoco

        self._mujoco = mujoco
        self.task = task
        self.image_size = image_size
        self.action_mode = action_mode
        self.delta_scale = delta_scale
        self.fixed_reset = fixed_reset
        self.stack_probability = stack_probability
        self.goal = np.asarray(goal, dtype=np.float64)
        self.with_labels = labels
        self.action_repeat = int(action_repeat)
        self.arms = bool(arms)
        self.render_mode = render_mode
        self.n_cubes = 1 if task == "push" else 2
        self.model = mujoco.MjModel.from_xml_string(_scene_xml(self.n_cubes, arms=self.arms))
        self.data = mujoco.MjData(self.model)
        self._renderer = None  # created lazily, inside the process that renders
        m = self.model
        self._finger_geoms = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"finger{i}") for i in range(3)]
        self._cube_geoms = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"cube{i}") for i in range(self.n_cubes)]
        self._label_of_geom = np.zeros(m.ngeom + 1, dtype=np.uint8)  # index 0 <-> geom id -1
        for label, gid in enumerate(self._finger_geoms + self._cube_geoms, start=1):
            self._label_of_geom[gid + 1] = label
        self._cube_qpos = [
            int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"cube{i}")]) for i in range(self.n_cubes)
        ]
        self._finger_qpos = np.array(
            [
                int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"finger{i}_{a}")])
                for i in range(3)
                for a in "xyz"
            ]
        )
        self._ctrl_lo, self._ctrl_hi = m.actuator_ctrlrange[:, 0].copy(), m.actuator_ctrlrange[:, 1].copy()
        s = image_size
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(9,), dtype=np.float32)
        self.observation_space = gym.spaces.Dict(
            {
                "pixels": gym.spaces.Box(0, 255, shape=(3, s, s), dtype=np.uint8),
                "labels": gym.spaces.Box(0, 3 + self.n_cubes, shape=(s, s), dtype=np.uint8),
                "object_poses": gym.spaces.Box(-np.inf, np.inf, shape=(self.n_cubes, 7), dtype=np.float32),
                "fingertip_positions": gym.spaces.Box(-np.inf, np.inf, shape=(3, 3), dtype=np.float32),
            }
        )

    # ----------------------------------------------------------------------- actions and state
    def targets_from_action(self, action: np.ndarray) -> np.ndarray:
        """The fingertip targets ``float64 [9]`` (metres, three (x, y, z)) that ``step`` and
        :meth:`simulate` set for ``action [9]`` (clipped to ``[-1, 1]``): in absolute mode the
        action box mapped onto the targets' box, in delta mode the current targets plus
        ``action * delta_scale``, clipped to the box."""
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(9), -1.0, 1.0)
        if self.action_mode == "delta":
            return np.clip(self.data.ctrl + a * self.delta_scale, self._ctrl_lo, self._ctrl_hi)
        return self._ctrl_lo + (a + 1.0) * 0.5 * (self._ctrl_hi - self._ctrl_lo)

    def action_of_targets(self, targets: np.ndarray | None = None) -> np.ndarray:
        """The absolute-mode action ``float64 [9]`` whose targets are ``targets [9]`` (metres;
        default: the current ones), the inverse of :meth:`targets_from_action` in absolute mode
        (not clipped: targets outside the box give actions outside ``[-1, 1]``)."""
        t = self.data.ctrl if targets is None else np.asarray(targets, dtype=np.float64).reshape(9)
        return 2 * (t - self._ctrl_lo) / (self._ctrl_hi - self._ctrl_lo) - 1

    @property
    def target_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The fingertip targets' box: copies of its low and high corners, each ``float64 [9]``."""
        return self._ctrl_lo.copy(), self._ctrl_hi.copy()

    def object_poses(self) -> np.ndarray:
        """The cubes' poses ``float64 [C, 7]`` (position, quaternion wxyz), copied from the state
        (the observation's ``object_poses`` in float32)."""
        return np.stack([self.data.qpos[a : a + 7] for a in self._cube_qpos])

    def fingertip_positions(self) -> np.ndarray:
        """The fingertips' positions ``float64 [3, 3]``, copied from the state (the observation's
        ``fingertip_positions`` in float32)."""
        return self.data.qpos[self._finger_qpos].reshape(3, 3)

    def place_cube(self, xy: np.ndarray, index: int = 0) -> None:
        """Move cube ``index``'s centre to ``xy [2]`` (metres, its height and orientation kept)
        and recompute the derived quantities (``mj_forward``); velocities are kept."""
        if not 0 <= index < self.n_cubes:
            raise ValueError(f"index must lie in [0, {self.n_cubes}) for TriFinger {self.task}; got {index}.")
        adr = self._cube_qpos[index]
        self.data.qpos[adr : adr + 2] = np.asarray(xy, dtype=np.float64).reshape(2)
        self._mujoco.mj_forward(self.model, self.data)

    def get_state(self) -> dict[str, np.ndarray]:
        """Copies of everything :meth:`set_state` needs to resume the simulation exactly:
        ``time [1]``, ``qpos [16 | 23]``, ``qvel [15 | 21]`` (Push | Stack), ``act [0]`` (the
        actuators have no internal state), ``ctrl [9]`` (the fingertip targets) and
        ``qacc_warmstart`` (``qvel``'s shape; the constraint solver starts from it, so a restored
        step is bitwise the one it would have been)."""
        d = self.data
        return {
            "time": np.array([d.time]),
            "qpos": d.qpos.copy(),
            "qvel": d.qvel.copy(),
            "act": d.act.copy(),
            "ctrl": d.ctrl.copy(),
            "qacc_warmstart": d.qacc_warmstart.copy(),
        }

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Restore a :meth:`get_state` of this env (or of one with the same task) and recompute
        the derived quantities (``mj_forward``); the next :meth:`simulate` or ``step`` continues
        from it exactly."""
        d = self.data
        missing = [k for k in STATE_KEYS if k not in state]
        if missing:
            raise KeyError(f"set_state needs the keys {STATE_KEYS} of get_state(); {missing} missing.")
        targets = {"time": np.empty(1), "qpos": d.qpos, "qvel": d.qvel, "act": d.act, "ctrl": d.ctrl,
                   "qacc_warmstart": d.qacc_warmstart}  # fmt: skip
        for key, target in targets.items():
            value = np.asarray(state[key], dtype=np.float64)
            if value.shape != target.shape:
                raise ValueError(
                    f"set_state: {key} must have shape {target.shape} (TriFinger {self.task}); got "
                    f"{value.shape}. Pass a get_state() of an env with the same task."
                )
        d.time = float(np.asarray(state["time"]).reshape(-1)[0])
        for key in ("qpos", "qvel", "act", "ctrl", "qacc_warmstart"):
            targets[key][:] = state[key]
        self._mujoco.mj_forward(self.model, d)

    def simulate(self, action: np.ndarray) -> float:
        """One env step without rendering: set the targets of ``action [9]``
        (:meth:`targets_from_action`), advance ``SUBSTEPS * action_repeat`` physics steps and
        return the reward (:meth:`reward`). ``step`` is this plus the observation."""
        self.data.ctrl[:] = self.targets_from_action(action)
        self._mujoco.mj_step(self.model, self.data, nstep=SUBSTEPS * self.action_repeat)
        return self.reward()

    def reward(self) -> float:
        """The current state's reward: Push, minus the cube-to-goal distance in the plane (m);
        Stack, the height of the highest cube's centre above resting height (m)."""
        poses = [self.data.qpos[a : a + 3] for a in self._cube_qpos]
        if self.task == "push":
            return -float(np.linalg.norm(poses[0][:2] - self.goal))
        return float(max(p[2] for p in poses) - CUBE_HALF)

    def frame(self) -> np.ndarray:
        """The current state rendered by the fixed camera: ``uint8 [3, S, S]`` (no label pass).

        It draws the positions MuJoCo last computed: after ``step`` or :meth:`simulate` those of the
        last physics substep's start (``mj_step`` computes them before it integrates; the
        observations have always been drawn so), after ``reset``, :meth:`set_state` or
        :meth:`place_cube` those of the state itself."""
        if self._renderer is None:
            self._renderer = self._make_renderer()
        self._renderer.update_scene(self.data, camera="main")
        return self._renderer.render().transpose(2, 0, 1).copy()

    # --------------------------------------------------------------------------------- helpers
    def _make_renderer(self):
        from mujoco.rendering.classic import gl_context

        backend = getattr(gl_context.GLContext, "__module__", None)
        if os.environ.get("MUJOCO_GL", "").lower() == "egl" and backend != "mujoco.egl":
            # mujoco was imported (by torchrl, say) before MUJOCO_GL=egl was set and picked another
            # backend (GLFW needs a display): switch the renderer to EGL.
            try:
                from mujoco.egl import GLContext
            except Exception as err:
                raise RuntimeError(
                    "MuJoCo could not load its EGL backend. Set MUJOCO_GL=egl before anything "
                    "imports mujoco (import torchrl_compas first, or export MUJOCO_GL=egl), and "
                    "check that Mesa's libEGL is installed."
                ) from err
            gl_context.GLContext = GLContext
        return self._mujoco.Renderer(self.model, self.image_size, self.image_size)

    def _render(self) -> tuple[np.ndarray, np.ndarray | None]:
        """``pixels uint8 [3, S, S]`` and, with ``labels=True``, the label map ``uint8 [S, S]``."""
        rgb = self.frame()
        labels = None
        if self.with_labels:
            r = self._renderer
            r.enable_segmentation_rendering()
            r.update_scene(self.data, camera="main")
            seg = r.render()
            r.disable_segmentation_rendering()
            geom = np.where(seg[..., 1] == int(self._mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
            labels = self._label_of_geom[geom + 1]
            if self.arms:
                # tendon i is fingertip i's arm, labelled as the fingertip (label i + 1)
                arm = seg[..., 1] == int(self._mujoco.mjtObj.mjOBJ_TENDON)
                labels = np.where(arm, seg[..., 0] + 1, labels).astype(np.uint8)
        return rgb, labels

    def _obs(self) -> dict[str, Any]:
        rgb, labels = self._render()
        if labels is None:
            labels = np.zeros(rgb.shape[1:], dtype=np.uint8)
        poses = self.object_poses().astype(np.float32)
        fingers = self.fingertip_positions().astype(np.float32)
        return {"pixels": rgb, "labels": labels, "object_poses": poses, "fingertip_positions": fingers}

    def _place(self, rng: np.random.Generator) -> None:
        qpos = self.data.qpos
        r_max = ARENA_RADIUS - 2 * CUBE_HALF
        placed: list[np.ndarray] = []
        for i, adr in enumerate(self._cube_qpos):
            if i == 1 and rng.random() < self.stack_probability:
                xy, z = placed[0].copy(), 3 * CUBE_HALF + 0.002
            else:
                while True:
                    xy = rng.uniform(-r_max, r_max, size=2)
                    if np.linalg.norm(xy) < r_max and all(np.linalg.norm(xy - p) > 3 * CUBE_HALF for p in placed):
                        break
                z = CUBE_HALF
            yaw = rng.uniform(-np.pi, np.pi)
            qpos[adr : adr + 3] = (*xy, z)
            qpos[adr + 3 : adr + 7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
            placed.append(xy)
        # fingertips start spread out, high above the floor, away from the cubes
        for i in range(3):
            a = 2 * np.pi * i / 3 + (0.0 if self.fixed_reset else rng.uniform(-0.3, 0.3))
            target = np.array([0.12 * np.cos(a), 0.12 * np.sin(a), 0.1])
            qpos[self._finger_qpos[3 * i : 3 * i + 3]] = target
            self.data.ctrl[3 * i : 3 * i + 3] = target

    # ------------------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        mj = self._mujoco
        mj.mj_resetData(self.model, self.data)
        rng = np.random.default_rng(0) if self.fixed_reset else self.np_random
        self._place(rng)
        mj.mj_forward(self.model, self.data)
        return self._obs(), {}

    def step(self, action):
        reward = self.simulate(action)
        return self._obs(), reward, False, False, {}

    def render(self):
        return self._render()[0].transpose(1, 2, 0)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def push_goal_frame(image_size: int, goal: tuple[float, float] = DEFAULT_GOAL, seed: int = 0) -> np.ndarray:
    """The Push frame ``uint8 [3, S, S]`` (``S = image_size``) of what the task asks for: the
    scene of ``reset(seed=seed)`` with the cube's centre moved to ``goal`` (the fingertips where
    the reset put them), rendered without a physics step."""
    env = TriFingerEnv("push", image_size=image_size, goal=goal, labels=False)
    try:
        env.reset(seed=seed)
        env.place_cube(env.goal)
        return env.frame()
    finally:
        env.close()


ENV_IDS = {"push": "TriFingerPush-v0", "stack": "TriFingerStack-v0"}


def register_envs() -> None:
    """Register ``TriFingerPush-v0`` and ``TriFingerStack-v0`` with gymnasium (idempotent)."""
    if gym is None:
        raise ImportError("TriFinger needs gymnasium: pip install 'torchrl-compas[mujoco]'.")
    for task, env_id in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=f"{__name__}:TriFingerEnv", kwargs={"task": task})


class TriFingerGymEnv(InitFlag, GymEnv):
    """A TriFinger gymnasium id as a TorchRL ``GymEnv``, with ``is_init`` as an ``InitTracker``
    would add it (:class:`~torchrl_compas.envs.init_flag.InitFlag`)."""


def make_trifinger_env(
    task: Literal["push", "stack"] = "push",
    image_size: int = 96,
    *,
    seed: int | None = None,
    device: str = "cpu",
    **kwargs: Any,
):
    """TriFinger Push or Stack as a TorchRL ``GymEnv`` (``pixels uint8 [3, S, S]``, ``labels``,
    ``object_poses``, ``fingertip_positions``, ``is_init``; a 9-d ``Bounded(-1, 1)`` action).

    Args:
        task: ``"push"`` or ``"stack"``.
        image_size: camera resolution.
        seed: seeds resets when given.
        device: env device.
        **kwargs: passed to ``gymnasium.make`` (``max_episode_steps``) and :class:`TriFingerEnv`
            (``action_mode``, ``fixed_reset``, ``stack_probability``, ``goal``, ``labels``, ...).
    """
    if task not in TASKS:
        raise ValueError(f"Unknown TriFinger task {task!r}; expected one of {TASKS}.")
    register_envs()
    env = TriFingerGymEnv(ENV_IDS[task], image_size=image_size, device=device, **kwargs)
    if seed is not None:
        env.set_seed(seed)
    return env
