"""The 10x10 Gridworld of Appendix I.3, as a TabularMDP and as the Gymnasium env
``kspin/Gridworld-v0``.

The paper's Gridworld layout is not published (neither in the paper nor in its authors'
library), so this module defines one, with the paper's ingredients: 10 reward "smileys"
worth +10 each, terminal "endpoints" (game over), and "transfer points" that teleport the
agent to a fixed cell. The state is the cell, so the world is Markov in the cell.

Layout (row 0 at the top; ``S`` smiley, ``E`` endpoint, ``T``/``t`` transfer point and its
target, ``.`` plain)::

       0 1 2 3 4 5 6 7 8 9
    0  . . . . . t . . . S
    1  . . . S . . . E . .
    2  . . T . . . S . . .
    3  S . . . E . . . . .
    4  . . E . . t . . S .
    5  . . . . S . . . . T
    6  . S . . . . E . . .
    7  E . . . . t . S . .
    8  . . . S . . . . E .
    9  . . T . . E . . . S

Transfer points: (2,2) -> (7,5), (5,9) -> (0,5), (9,2) -> (4,5).

Rules:

* Actions ``0 left, 1 down, 2 right, 3 up`` (FrozenLake's order). A move into the border
  leaves the agent where it is. With ``slip > 0`` the move goes to each of the two
  perpendicular directions with probability ``slip / 2``.
* Entering a transfer point moves the agent on to its target in the same step.
* A step that ends on a smiley, coming from another cell, pays +10 (a smiley is not used
  up: that would make the state more than the cell). All other steps pay 0.
* Endpoints are terminal (absorbing, zero reward).
* Start: uniform over the plain cells (``.``), the paper's "random locations".
* Episodes of the Gymnasium env are truncated after 100 steps (the paper's evaluation
  walks 100 steps).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .mdp import TabularMDP, invalid

__all__ = ["gridworld", "GridworldEnv", "draw_gridworld", "GRIDWORLD_LAYOUT", "TRANSFERS"]

GRIDWORLD_LAYOUT: tuple[str, ...] = (
    ".....t...S",
    "...S...E..",
    "..T...S...",
    "S...E.....",
    "..E..t..S.",
    "....S....T",
    ".S....E...",
    "E....t.S..",
    "...S....E.",
    "..T..E...S",
)
TRANSFERS: dict[tuple[int, int], tuple[int, int]] = {(2, 2): (7, 5), (5, 9): (0, 5), (9, 2): (4, 5)}
SMILEY_REWARD = 10.0
MAX_EPISODE_STEPS = 100
# left, down, right, up (row, col) offsets
_MOVES = ((0, -1), (1, 0), (0, 1), (-1, 0))
_PERPENDICULAR = {0: (1, 3), 1: (0, 2), 2: (1, 3), 3: (0, 2)}


def _check_slip(slip: float) -> float:
    try:
        s = float(slip)
    except (TypeError, ValueError):
        raise invalid("slip", slip, "a number in [0, 1]") from None
    if not 0.0 <= s <= 1.0:
        raise invalid("slip", s, "a number in [0, 1]")
    return s


def _cells(layout: tuple[str, ...]) -> tuple[int, int]:
    return len(layout), len(layout[0])


def _step_cell(layout: tuple[str, ...], cell: tuple[int, int], direction: int) -> tuple[int, int]:
    """Where one move in ``direction`` from ``cell`` ends: border bump, then teleport."""
    nr, nc = _cells(layout)
    r, c = cell[0] + _MOVES[direction][0], cell[1] + _MOVES[direction][1]
    if not (0 <= r < nr and 0 <= c < nc):
        r, c = cell
    return TRANSFERS.get((r, c), (r, c))


def _outcomes(slip: float, action: int) -> list[tuple[int, float]]:
    out = [(action, 1.0 - slip)]
    if slip > 0:
        out += [(d, slip / 2) for d in _PERPENDICULAR[action]]
    return out


def gridworld(gamma: float = 0.99, slip: float = 0.0) -> TabularMDP:
    """The 10x10 Gridworld (module docstring) as a TabularMDP with ``R[s, a, s']`` kept.

    States are cells ``s = 10 row + col``; ``info`` holds the layout and the cell types.
    ``gamma`` defaults to 0.99 (the paper's Gridworld runs use DQN-style discounting).
    """
    slip = _check_slip(slip)
    layout = GRIDWORLD_LAYOUT
    nr, nc = _cells(layout)
    S, A = nr * nc, 4
    kind = np.array([ch for row in layout for ch in row])
    P = np.zeros((S, A, S))
    Rsas = np.zeros((S, A, S))
    for s in range(S):
        cell = divmod(s, nc)
        if kind[s] == "E":
            P[s, :, s] = 1.0
            continue
        for a in range(A):
            for d, p in _outcomes(slip, a):
                if p == 0.0:
                    continue
                r2, c2 = _step_cell(layout, cell, d)
                s2 = r2 * nc + c2
                P[s, a, s2] += p
                if kind[s2] == "S" and s2 != s:
                    Rsas[s, a, s2] = SMILEY_REWARD
    plain = kind == "."
    d0 = plain / plain.sum()
    return TabularMDP(
        P, Rsas, d0, gamma, terminal=kind == "E", name="Gridworld-10x10",
        state_labels=tuple(f"{s // nc},{s % nc}:{kind[s]}" for s in range(S)),
        action_labels=("left", "down", "right", "up"),
        info={"layout": layout, "kind": kind.reshape(nr, nc), "transfers": dict(TRANSFERS),
              "slip": slip},
    )


class GridworldEnv(gym.Env):
    """Gymnasium env of the Gridworld; its dynamics equal :func:`gridworld`'s tabular model.

    Observation: ``Discrete(100)`` (the cell). Action: ``Discrete(4)``. The env simulates the
    rules directly (draw the actual direction, move, bump, teleport, pay), with
    ``self.np_random``; a test checks the sampled transitions against the tabular ``P``.
    """

    metadata = {"render_modes": ["ansi"], "render_fps": 4}

    def __init__(self, slip: float = 0.0, render_mode: str | None = None):
        self.slip = _check_slip(slip)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise invalid("render_mode", render_mode,
                          f"None or one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.layout = GRIDWORLD_LAYOUT
        self.nrow, self.ncol = _cells(self.layout)
        self.kind = np.array([ch for row in self.layout for ch in row])
        self.observation_space = spaces.Discrete(self.nrow * self.ncol)
        self.action_space = spaces.Discrete(4)
        self._starts = np.flatnonzero(self.kind == ".")
        self.s: int | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.s = int(self._starts[self.np_random.integers(len(self._starts))])
        return self.s, {}

    def step(self, action):
        if self.s is None:
            raise RuntimeError("GridworldEnv.step called before reset()")
        if not self.action_space.contains(action):
            raise invalid("action", action, "an integer in [0, 3]")
        a = int(action)
        if self.kind[self.s] == "E":
            return self.s, 0.0, True, False, {}
        u = self.np_random.random()
        direction = a
        if self.slip > 0 and u < self.slip:
            direction = _PERPENDICULAR[a][0 if u < self.slip / 2 else 1]
        r2, c2 = _step_cell(self.layout, divmod(self.s, self.ncol), direction)
        s2 = r2 * self.ncol + c2
        reward = SMILEY_REWARD if (self.kind[s2] == "S" and s2 != self.s) else 0.0
        self.s = s2
        return s2, reward, bool(self.kind[s2] == "E"), False, {}

    def render(self):
        if self.render_mode != "ansi":
            return None
        rows = []
        for r in range(self.nrow):
            line = []
            for c in range(self.ncol):
                s = r * self.ncol + c
                line.append("A" if s == self.s else self.kind[s])
            rows.append(" ".join(line))
        return "\n".join(rows) + "\n"


def draw_gridworld(mdp: TabularMDP | None = None, values: np.ndarray | None = None,
                   policy: np.ndarray | None = None, ax=None):
    """Draw the layout (optionally a value per cell as colour and a policy as arrows).

    Returns the matplotlib ``Figure``. ``values``: shape (100,); ``policy``: (100, 4).
    """
    import matplotlib

    if ax is None:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    mdp = gridworld() if mdp is None else mdp
    kind = mdp.info["kind"]
    nr, nc = kind.shape
    if ax is None:
        fig, ax = plt.subplots(figsize=(6, 6))
    else:
        fig = ax.figure
    if values is not None:
        v = np.asarray(values, dtype=float).reshape(nr, nc)
        im = ax.imshow(v, cmap="viridis", origin="upper")
        fig.colorbar(im, ax=ax, fraction=0.046, label="value")
    else:
        ax.imshow(np.zeros((nr, nc)), cmap="Greys", vmin=0, vmax=1, origin="upper")
    style = {"S": ("*", "gold", "smiley +10"), "E": ("X", "crimson", "endpoint (terminal)"),
             "T": (">", "royalblue", "transfer point"), "t": ("o", "royalblue", "transfer target")}
    for ch, (marker, col, _) in style.items():
        rr, cc = np.nonzero(kind == ch)
        ax.scatter(cc, rr, marker=marker, s=260, c=col, edgecolors="black", linewidths=0.8,
                   zorder=3)
    for (r0, c0), (r1, c1) in mdp.info["transfers"].items():
        ax.annotate("", xy=(c1, r1), xytext=(c0, r0),
                    arrowprops={"arrowstyle": "->", "color": "royalblue", "alpha": 0.5,
                                "connectionstyle": "arc3,rad=0.2"})
    if policy is not None:
        pol = np.asarray(policy, dtype=float)
        for s in range(nr * nc):
            r, c = divmod(s, nc)
            if kind[r, c] in "ET":
                continue
            a = int(np.argmax(pol[s]))
            dr, dc = _MOVES[a]
            ax.arrow(c - 0.25 * dc, r - 0.25 * dr, 0.4 * dc, 0.4 * dr, head_width=0.15,
                     color="white" if values is not None else "black", length_includes_head=True)
    ax.set_xticks(range(nc))
    ax.set_yticks(range(nr))
    ax.set_xticks(np.arange(-0.5, nc), minor=True)
    ax.set_yticks(np.arange(-0.5, nr), minor=True)
    ax.grid(which="minor", color="grey", linewidth=0.5)
    ax.tick_params(which="minor", length=0)
    handles = [plt.Line2D([], [], linestyle="", marker=mk, color=col, markeredgecolor="black",
                          label=lab) for mk, col, lab in style.values()]
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.06), ncol=2,
              fontsize=8, frameon=False)
    ax.set_title("kspin Gridworld 10x10 (Appendix I.3 layout defined by kspin)")
    return fig


def register() -> None:
    """Register ``kspin/Gridworld-v0`` with Gymnasium (idempotent)."""
    if "kspin/Gridworld-v0" not in gym.registry:
        gym.register(
            id="kspin/Gridworld-v0",
            entry_point="kspin.exact.gridworld:GridworldEnv",
            max_episode_steps=MAX_EPISODE_STEPS,
        )
