"""Matplotlib drawings shared by the experiments: grid maps, episode frames, belief bars.

Colours follow the paper's Fig. 6: obstacles red, ``S_green`` green, the hiding cell
yellow.  Everything renders off-screen (Agg) to PNG.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402

from ..files.outputs import safe_output  # noqa: E402
from ..domains.grid import Cell, Grid  # noqa: E402

FREE, OBSTACLE, GREEN, HIDING, START = range(5)
CELL_COLOURS = ListedColormap(["#ffffff", "#d62728", "#2ca02c", "#ffdd44", "#c7d7f0"])


def draw_cells(ax, grid: Grid, marks: dict[int, list[Cell]] | None = None, grid_lines: bool = True) -> None:
    """Obstacles in red and marked cells (``GREEN``, ``HIDING``, ``START``) in their colours."""
    image = np.where(grid.blocked, OBSTACLE, FREE)
    for kind, cells in (marks or {}).items():
        for cell in cells:
            image[cell] = kind
    ax.imshow(image, cmap=CELL_COLOURS, vmin=0, vmax=len(CELL_COLOURS.colors) - 1, interpolation="nearest")
    if grid_lines and grid.n_rows <= 30:
        ax.set_xticks(np.arange(-0.5, grid.n_cols, 1), minor=True)
        ax.set_yticks(np.arange(-0.5, grid.n_rows, 1), minor=True)
        ax.grid(which="minor", color="#999999", linewidth=0.5)
        ax.tick_params(which="minor", length=0)
    ax.set_xticks([])
    ax.set_yticks([])


def draw_trail(ax, cells: list[Cell], colour: str, marker: str, label: str | None = None) -> None:
    """A path of cells (row, col) with its current position emphasised."""
    rows = [c[0] for c in cells]
    cols = [c[1] for c in cells]
    ax.plot(cols, rows, "-", color=colour, alpha=0.6, linewidth=1.5)
    ax.plot(cols[-1], rows[-1], marker, color=colour, markersize=9, markeredgecolor="black", label=label)


def draw_belief(ax, names: list[str], belief: np.ndarray, thresholds: list[float] | None = None,
                colours: list[str] | None = None, y_labels: bool = True) -> None:
    """Belief bars with the classification thresholds as dashed lines."""
    ax.bar(range(len(names)), belief, color=colours or "#4c72b0")
    for k, t in enumerate(thresholds or []):
        ax.hlines(t, k - 0.4, k + 0.4, colors="black", linestyles="dashed", linewidth=1)
    ax.set_ylim(0, 1)
    ax.set_xticks(range(len(names)), names, fontsize=7)
    ax.tick_params(axis="y", labelsize=7, labelleft=y_labels)


def save(fig, path: Path) -> Path:
    """Write ``fig`` to the PNG ``path`` atomically (see :mod:`~activeclass_ros.experiments.common`)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with safe_output(path, force=True) as temporary:
        fig.savefig(temporary, dpi=110, bbox_inches="tight", format="png")
    plt.close(fig)
    return path
