"""2D Shapes (Kipf et al., 2020, C-SWM): five objects on a 5x5 grid, moved one cell per action.

A cheap, deterministic benchmark: a good world model should rank almost perfectly on it.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, OneHot, Unbounded
from torchrl.envs import EnvBase

from torchrl_compas import keys as K
from torchrl_compas.envs.init_flag import IS_INIT, init_flag_spec
from torchrl_compas.envs.sizes import check_image_size

NUM_OBJECTS = 5
GRID = 5
DIRECTIONS = torch.tensor([[-1, 0], [0, 1], [1, 0], [0, -1]])  # up, right, down, left (row, col)
COLORS = torch.tensor([[230, 25, 75], [60, 180, 75], [0, 130, 200], [255, 225, 25], [240, 50, 230]], dtype=torch.uint8)
"""Red, green, blue, yellow, magenta: one colour per object."""
SHAPES = ("square", "circle", "triangle", "cross", "diamond")
START_POSITIONS = "start_positions"
"""The reset key of a chosen start scene, ``int64 [n, 2]``."""


def _shape_masks(cell: int) -> torch.Tensor:
    """``bool [5, cell, cell]`` masks of the five shapes."""
    c = (cell - 1) / 2
    y, x = torch.meshgrid(torch.arange(cell) - c, torch.arange(cell) - c, indexing="ij")
    r = cell / 2
    square = (y.abs() <= r * 0.8) & (x.abs() <= r * 0.8)
    circle = (x**2 + y**2) <= (r * 0.9) ** 2
    triangle = (y <= r * 0.8) & (y >= -r * 0.8) & (x.abs() <= (y + r * 0.8) * 0.55)
    cross = ((x.abs() <= r * 0.3) | (y.abs() <= r * 0.3)) & (x.abs() <= r * 0.9) & (y.abs() <= r * 0.9)
    diamond = (x.abs() + y.abs()) <= r * 0.95
    return torch.stack([square, circle, triangle, cross, diamond])


class Shapes2DEnv(EnvBase):
    """C-SWM's 2D Shapes grid world as a TorchRL env (batch size ``[]``).

    Observation: ``pixels uint8 [3, image_size, image_size]`` (a black 5x5 grid, each object a
    coloured shape in its cell), ``positions int64 [n, 2]`` (row, col of every object) and
    ``labels uint8 [image_size, image_size]`` (the ground-truth segmentation: 0 background, object
    i's pixels ``i + 1``, as TriFinger's; :meth:`render_labels`). Action:
    one-hot of 4n = object x direction (up, right, down, left); a move into a wall or another
    object leaves the scene unchanged. Reward 0, never done (cap episodes with ``max_steps`` or a
    ``StepCounter``).

    ``reset`` starts from random cells, or from the cells at :data:`START_POSITIONS`
    (``"start_positions"``) of the tensordict passed to it.

    Args:
        image_size: frame side; a multiple of 4 and at least 20 (64 for the paper splits).
        max_steps: truncate episodes after this many steps (None: never).
        seed: seeds the random initial placements.
        num_objects: n, the first n of the five objects (5: C-SWM's; fewer make a smaller task,
            e.g. for tests).
    """

    def __init__(
        self,
        image_size: int = 64,
        max_steps: int | None = None,
        seed: int | None = None,
        num_objects: int = NUM_OBJECTS,
    ) -> None:
        check_image_size("shapes", image_size)
        if isinstance(num_objects, bool) or not isinstance(num_objects, int) or not 1 <= num_objects <= NUM_OBJECTS:
            raise ValueError(f"num_objects must be an int in [1, {NUM_OBJECTS}]; got {num_objects!r}.")
        self.num_objects = num_objects
        super().__init__(batch_size=torch.Size([]))
        self.image_size = image_size
        self.max_steps = max_steps
        self.cell = image_size // GRID
        self.offset = (image_size - self.cell * GRID) // 2
        self._masks = _shape_masks(self.cell)
        self._rng = torch.Generator()
        self.positions = torch.zeros(num_objects, 2, dtype=torch.long)
        self.steps = 0
        self.observation_spec = Composite(
            pixels=Bounded(0, 255, shape=(3, image_size, image_size), dtype=torch.uint8),
            positions=Bounded(0, GRID - 1, shape=(num_objects, 2), dtype=torch.int64),
            labels=Bounded(0, num_objects, shape=(image_size, image_size), dtype=torch.uint8),
            is_init=init_flag_spec((1,)),  # as an InitTracker would add it
        )
        self.action_spec = OneHot(num_objects * 4)
        self.reward_spec = Unbounded(shape=(1,))
        self.done_spec = Composite(
            done=Categorical(2, shape=(1,), dtype=torch.bool),
            terminated=Categorical(2, shape=(1,), dtype=torch.bool),
            truncated=Categorical(2, shape=(1,), dtype=torch.bool),
        )
        self._set_seed(seed)

    def _set_seed(self, seed: int | None) -> None:
        self._rng.manual_seed(int(torch.randint(0, 2**62, ()).item()) if seed is None else seed)

    def render_positions(self, positions: torch.Tensor) -> torch.Tensor:
        """``int64 [n, 2]`` grid positions of the first n objects -> ``uint8 [3, H, W]`` frame."""
        img = torch.zeros(3, self.image_size, self.image_size, dtype=torch.uint8)
        c, o = self.cell, self.offset
        for i, (row, col) in enumerate(positions.tolist()):
            patch = img[:, o + row * c : o + (row + 1) * c, o + col * c : o + (col + 1) * c]
            patch[:, self._masks[i]] = COLORS[i].unsqueeze(1)
        return img

    def render_labels(self, positions: torch.Tensor) -> torch.Tensor:
        """``int64 [*, n, 2]`` grid positions -> ``uint8 [*, H, W]`` label maps: 0 background,
        ``i + 1`` on the pixels of object i's shape (the pixels :meth:`render_positions` colours).

        Examples:
            >>> env = Shapes2DEnv(image_size=20, num_objects=2)
            >>> labels = env.render_labels(torch.tensor([[0, 0], [4, 4]]))
            >>> labels.shape, labels.unique().tolist(), int(labels[2, 2]), int(labels[18, 18])
            (torch.Size([20, 20]), [0, 1, 2], 1, 2)
        """
        positions = torch.as_tensor(positions).long()
        lead, n = positions.shape[:-2], positions.shape[-2]
        if n > self._masks.shape[0] or positions.shape[-1] != 2:
            raise ValueError(f"positions must be [*, n <= {self._masks.shape[0]}, 2]; got {list(positions.shape)}.")
        flat = positions.reshape(-1, n, 2)
        c, o = self.cell, self.offset
        out = torch.zeros(flat.shape[0], self.image_size, self.image_size, dtype=torch.uint8)
        for i in range(n):
            for b, (row, col) in enumerate(flat[:, i].tolist()):
                patch = out[b, o + row * c : o + (row + 1) * c, o + col * c : o + (col + 1) * c]
                patch[self._masks[i]] = i + 1
        return out.reshape(*lead, self.image_size, self.image_size)

    def _obs(self) -> dict:
        return {
            K.PIXELS: self.render_positions(self.positions),
            "positions": self.positions.clone(),
            "labels": self.render_labels(self.positions),
        }

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        # a chosen scene (a goal-reaching task's start) only under its own key: collectors pass
        # the last observation, with its "positions", to the reset of the next episode
        start = None if tensordict is None else tensordict.get(START_POSITIONS, None)
        if start is not None:
            self.positions = self._checked_positions(start)
        else:
            cells = torch.randperm(GRID * GRID, generator=self._rng)[: self.num_objects]
            self.positions = torch.stack([cells // GRID, cells % GRID], dim=1)
        self.steps = 0
        false = torch.zeros(1, dtype=torch.bool)
        return TensorDict(
            {**self._obs(), IS_INIT: ~false, "done": false, "terminated": false, "truncated": false.clone()},
            batch_size=[],
        )

    def _checked_positions(self, positions: torch.Tensor) -> torch.Tensor:
        positions = torch.as_tensor(positions).to(torch.long)
        n = self.num_objects
        if positions.shape != (n, 2):
            raise ValueError(f"positions must be [{n}, 2] (row, col of each object); got {list(positions.shape)}.")
        if bool(((positions < 0) | (positions >= GRID)).any()):
            raise ValueError(f"positions must lie on the {GRID}x{GRID} grid; got {positions.tolist()}.")
        if len({tuple(p) for p in positions.tolist()}) < n:
            raise ValueError(f"two objects share a cell: {positions.tolist()}.")
        return positions.clone()

    def move(self, positions: torch.Tensor, action: int) -> torch.Tensor:
        """Positions after action index ``action`` (object ``action // 4``, direction ``action % 4``)."""
        obj, direction = divmod(int(action), 4)
        target = positions[obj] + DIRECTIONS[direction]
        inside = bool(((target >= 0) & (target < GRID)).all())
        free = not bool((positions == target).all(dim=1).any())
        if inside and free:
            positions = positions.clone()
            positions[obj] = target
        return positions

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = int(tensordict.get(K.ACTION).float().argmax())  # one-hot (bool, int or float) or float scores
        self.positions = self.move(self.positions, action)
        self.steps += 1
        truncated = torch.tensor([self.max_steps is not None and self.steps >= self.max_steps])
        return TensorDict(
            {
                **self._obs(),
                IS_INIT: torch.zeros(1, dtype=torch.bool),
                "reward": torch.zeros(1),
                "done": truncated.clone(),
                "terminated": torch.zeros(1, dtype=torch.bool),
                "truncated": truncated,
            },
            batch_size=[],
        )


def move_cells(cells: tuple[tuple[int, int], ...], action: int) -> tuple[tuple[int, int], ...]:
    """:meth:`Shapes2DEnv.move` on a tuple of ``(row, col)`` cells (for search: no tensors)."""
    obj, direction = divmod(int(action), 4)
    dr, dc = _DIRECTION_TUPLES[direction]
    r, c = cells[obj][0] + dr, cells[obj][1] + dc
    if not (0 <= r < GRID and 0 <= c < GRID) or (r, c) in cells:
        return cells
    return cells[:obj] + ((r, c),) + cells[obj + 1 :]


_DIRECTION_TUPLES = tuple(tuple(d) for d in DIRECTIONS.tolist())


def shortest_moves(start: torch.Tensor, goal: torch.Tensor, max_depth: int) -> list[int] | None:
    """Breadth-first search on the true dynamics: the shortest action sequence (action indices,
    as :meth:`Shapes2DEnv.move` reads them) from the scene ``start [n, 2]`` to ``goal [n, 2]``, or
    None when it needs more than ``max_depth`` moves.

    Examples:
        >>> shortest_moves(torch.tensor([[0, 0], [4, 4]]), torch.tensor([[1, 1], [4, 4]]), 3)
        [1, 2]
    """
    s = tuple(tuple(p) for p in torch.as_tensor(start).tolist())
    g = tuple(tuple(p) for p in torch.as_tensor(goal).tolist())
    if s == g:
        return []
    actions = range(4 * len(s))
    parent: dict = {s: None}
    frontier = [s]
    for _ in range(int(max_depth)):
        nxt = []
        for state in frontier:
            for a in actions:
                new = move_cells(state, a)
                if new in parent:
                    continue
                parent[new] = (state, a)
                if new == g:
                    path = []
                    while parent[new] is not None:
                        new, a_ = parent[new]
                        path.append(a_)
                    return path[::-1]
                nxt.append(new)
        frontier = nxt
    return None
