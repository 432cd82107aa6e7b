"""Maze layouts: parsing, cell <-> xy, path lengths, wall boxes, valid states.

Shared by the point mass (maze2d) and the ant (antmaze). A layout is a list of
equal-length strings: ``#`` wall, ``.`` or ``O`` free, ``G`` the goal cell
(free). Row 0 is the top line of the string. Cell (row, col) has its centre at
``x = col * scale``, ``y = (n_rows - 1 - row) * scale``, so a plot with y up
looks like the string.
"""

from __future__ import annotations

import collections
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

# A 3x3 room round the goal with the plus's four arm tips (LAYOUTS["4way_diamond"]); the 4way is it
# with a tail.
_DIAMOND = (
    "#######",
    "###.###",
    "##...##",
    "#..G..#",
    "##...##",
    "###.###",
    "#######",
)

LAYOUTS: dict[str, tuple[str, ...]] = {
    # D4RL's U-maze (maze2d-umaze): one route of 7 cells, the far end 6 cells from the goal.
    "umaze": (
        "#####",
        "#GOO#",
        "###O#",
        "#OOO#",
        "#####",
    ),
    # Sized to Table II (the paper names maze2d-1way/2way/4way-v1 but gives no layout): a controller
    # that follows the shortest path at full thrust needs 0.65-1.0 of Table II's OracleRL steps
    # from uniform starts (benchmarks/maze_scale.py; the README's scale table).
    # One route of 8 cells, the far end 7 cells from the goal.
    "1way": (
        "######",
        "#G...#",
        "####.#",
        "##...#",
        "######",
    ),
    # Two routes: a ring of 8 cells, the goal in its bottom-left corner (the paper's Fig. 5 puts it
    # at normalised (0.1, 0.1)), the far corner 4 cells away either way round.
    "2way": (
        "#####",
        "#...#",
        "#.#.#",
        "#G..#",
        "#####",
    ),
    # Four routes into the goal in a 3x3 room with the plus's arm tips, and a 3-cell tail from the top
    # tip out to the initial state: several paths from most states, as the paper says of every task but
    # 1way, and a far end a random policy seldom leaves (why this one of five: docs/environments.md).
    "4way": ("#######", "#...###", *_DIAMOND[1:]),
    # The diamond alone, the initial state the top tip, 2 cells out.
    "4way_diamond": _DIAMOND,
    # The 3x3 room alone: two shortest paths from each corner.
    "4way_room": (
        "#####",
        "#...#",
        "#.G.#",
        "#...#",
        "#####",
    ),
    # The room with a 3-cell tail from its top-left corner out to the initial state.
    "4way_room_tail": (
        "#######",
        "#..####",
        "##.####",
        "##...##",
        "##.G.##",
        "##...##",
        "#######",
    ),
    # Four arms of 2 cells around the goal: one path from each cell.
    "4way_plus": (
        "#######",
        "###.###",
        "###.###",
        "#..G..#",
        "###.###",
        "###.###",
        "#######",
    ),
    # 1.6-2x Table II's scale, kept as harder tasks (the layouts of the results before 2026-12-18).
    "1way_long": (
        "#######",
        "#G....#",
        "#####.#",
        "#.....#",
        "#.#####",
        "#.....#",
        "#######",
    ),
    "2way_long": (
        "#######",
        "#G....#",
        "#.###.#",
        "#.###.#",
        "#.....#",
        "#######",
    ),
    "4way_long": (
        "#######",
        "#.....#",
        "#.#O#.#",
        "#OOGOO#",
        "#.#O#.#",
        "#.....#",
        "#######",
    ),
}


@dataclasses.dataclass(frozen=True)
class Maze:
    """Geometry of one layout at one scale (metres per cell)."""

    layout: tuple[str, ...]
    scale: float = 1.0

    def __post_init__(self):
        widths = {len(row) for row in self.layout}
        if len(widths) != 1:
            raise ValueError(f"maze rows have different lengths: {sorted(widths)}")
        bad = set("".join(self.layout)) - set("#.OG")
        if bad:
            raise ValueError(f"unknown maze characters {sorted(bad)}; use '#', '.', 'O', 'G'")
        if "".join(self.layout).count("G") != 1:
            raise ValueError("a maze needs exactly one goal cell 'G'")

    @property
    def n_rows(self) -> int:
        return len(self.layout)

    @property
    def n_cols(self) -> int:
        return len(self.layout[0])

    def is_wall(self, row: int, col: int) -> bool:
        return self.layout[row][col] == "#"

    @property
    def free_cells(self) -> list[tuple[int, int]]:
        """Free cells (goal included) in reading order."""
        return [(r, c) for r in range(self.n_rows) for c in range(self.n_cols) if not self.is_wall(r, c)]

    @property
    def goal_cell(self) -> tuple[int, int]:
        for r, row in enumerate(self.layout):
            if "G" in row:
                return r, row.index("G")
        raise AssertionError("unreachable: validated in __post_init__")

    def cell_xy(self, row: int, col: int) -> np.ndarray:
        """Centre of a cell in metres."""
        return np.array([col * self.scale, (self.n_rows - 1 - row) * self.scale], np.float32)

    def extent(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Centre and half-size (x, y) in metres of the maze's bounding box, walls included."""
        centre = ((self.n_cols - 1) / 2 * self.scale, (self.n_rows - 1) / 2 * self.scale)
        return centre, (self.n_cols / 2 * self.scale, self.n_rows / 2 * self.scale)

    def xy_cell(self, xy: np.ndarray) -> tuple[int, int]:
        """The cell containing a point (nearest centre)."""
        col = int(np.round(xy[0] / self.scale))
        row = int(self.n_rows - 1 - np.round(xy[1] / self.scale))
        return row, col

    @property
    def goal_xy(self) -> np.ndarray:
        return self.cell_xy(*self.goal_cell)

    def path_lengths(self) -> dict[tuple[int, int], int]:
        """Breadth-first distance in cells from the goal to every reachable free cell."""
        dist = {self.goal_cell: 0}
        queue = collections.deque([self.goal_cell])
        while queue:
            here = queue.popleft()
            for there in self.neighbours(here):
                if there not in dist:
                    dist[there] = dist[here] + 1
                    queue.append(there)
        return dist

    def neighbours(self, cell: tuple[int, int]) -> list[tuple[int, int]]:
        """The free cells next to ``cell`` (up, down, left, right)."""
        r, c = cell
        candidates = ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1))
        return [
            (nr, nc)
            for nr, nc in candidates
            if 0 <= nr < self.n_rows and 0 <= nc < self.n_cols and not self.is_wall(nr, nc)
        ]

    @property
    def goal_routes(self) -> int:
        """How many directions the goal cell is entered from: its free neighbours."""
        return len(self.neighbours(self.goal_cell))

    def shortest_path_count(self, cell: tuple[int, int]) -> int:
        """How many distinct shortest paths lead from ``cell`` to the goal (2 across a ring)."""
        lengths = self.path_lengths()
        counts = {self.goal_cell: 1}
        for here in sorted(lengths, key=lengths.get)[1:]:
            counts[here] = sum(
                counts[n] for n in self.neighbours(here) if lengths.get(n) == lengths[here] - 1
            )
        return counts[cell]

    @property
    def farthest_cell(self) -> tuple[int, int]:
        """The free cell farthest from the goal by path length; first in reading order on ties."""
        dist = self.path_lengths()
        best = max(dist.values())
        return next(cell for cell in self.free_cells if dist.get(cell) == best)

    def wall_boxes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Walls merged into few axis-aligned boxes, as (centre_xy, half_size_xy).

        Fewer boxes means fewer collision pairs per step. Greedy cover: from each
        uncovered wall cell in reading order, extend right, then down while the
        whole row segment is uncovered wall.
        """
        covered = np.zeros((self.n_rows, self.n_cols), bool)
        boxes = []
        for r in range(self.n_rows):
            for c in range(self.n_cols):
                if covered[r, c] or not self.is_wall(r, c):
                    continue
                c_end = c
                while c_end + 1 < self.n_cols and self.is_wall(r, c_end + 1) and not covered[r, c_end + 1]:
                    c_end += 1
                r_end = r
                while r_end + 1 < self.n_rows and all(
                    self.is_wall(r_end + 1, cc) and not covered[r_end + 1, cc] for cc in range(c, c_end + 1)
                ):
                    r_end += 1
                covered[r : r_end + 1, c : c_end + 1] = True
                top_left, bottom_right = self.cell_xy(r, c), self.cell_xy(r_end, c_end)
                centre = (top_left + bottom_right) / 2
                half = (np.abs(bottom_right - top_left) + self.scale) / 2
                boxes.append((centre, half))
        return boxes

    def free_cell_centres(self) -> jax.Array:
        """``[n_free, 2]`` centres of the free cells, reading order."""
        return jnp.asarray(np.stack([self.cell_xy(*cell) for cell in self.free_cells]))

    def sample_free_xy(self, key: jax.Array, noise: float) -> jax.Array:
        """A uniformly chosen free cell's centre plus U(-noise, noise) per coordinate."""
        key_cell, key_noise = jax.random.split(key)
        centres = self.free_cell_centres()
        index = jax.random.randint(key_cell, (), 0, centres.shape[0])
        return centres[index] + jax.random.uniform(key_noise, (2,), minval=-noise, maxval=noise)

    def cells_of(self, xy: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Row and column (int32, traceable, not clipped to the maze) of the cell whose centre is
        nearest each point ``[..., 2]``: ``xy_cell`` for arrays."""
        col = jnp.round(xy[..., 0] / self.scale).astype(jnp.int32)
        row = (self.n_rows - 1 - jnp.round(xy[..., 1] / self.scale)).astype(jnp.int32)
        return row, col

    def in_free_cell(self, xy: jax.Array) -> jax.Array:
        """True where a point lies inside a free cell (traceable)."""
        row, col = self.cells_of(xy)
        free = jnp.asarray(np.array([[ch != "#" for ch in line] for line in self.layout]))
        inside = (row >= 0) & (row < self.n_rows) & (col >= 0) & (col < self.n_cols)
        return inside & free[jnp.clip(row, 0, self.n_rows - 1), jnp.clip(col, 0, self.n_cols - 1)]

    def grid(self, resolution: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points ``resolution`` apart over the maze: x ``[W]``, y ``[H]``, and free ``[H, W]``."""
        lo = -0.5 * self.scale
        xs = np.arange(lo + resolution / 2, (self.n_cols - 0.5) * self.scale, resolution, dtype=np.float32)
        ys = np.arange(lo + resolution / 2, (self.n_rows - 0.5) * self.scale, resolution, dtype=np.float32)
        xx, yy = np.meshgrid(xs, ys)
        free = np.asarray(self.in_free_cell(jnp.stack([xx, yy], axis=-1)))
        return xs, ys, free
