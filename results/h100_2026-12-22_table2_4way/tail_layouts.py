"""Two 4way candidates with a tail corridor out to the initial state (not registered envs), measured
by benchmarks/maze_scale.py:

    cd results/h100_2026-12-22_table2_4way && python tail_layouts.py > tail_layouts.txt
"""

import sys
from pathlib import Path

import envs
from envs import maze
from envs.maze2d import Maze2d

CANDIDATES = {
    # The 3x3 room round the goal with a 3-cell tail from its top-left corner.
    "4way_room_tail": ("#######", "#..####", "##.####", "##...##", "##.G.##", "##...##", "#######"),
    # The diamond (maze2d_4way) with a 3-cell tail from its top tip.
    "4way_diamond_tail": (
        "#######",
        "#...###",
        "###.###",
        "##...##",
        "#..G..#",
        "##...##",
        "###.###",
        "#######",
    ),
}


def main() -> int:
    for name, rows in CANDIDATES.items():
        maze.LAYOUTS[name] = rows
        envs._REGISTRY[f"maze2d_{name}"] = lambda name=name: Maze2d(name)
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
    import maze_scale

    return maze_scale.main(["--env", ",".join(f"maze2d_{n}" for n in CANDIDATES), "--episodes", "500"])


if __name__ == "__main__":
    raise SystemExit(main())
