"""Drawing in the style of the paper's Fig. 7 (matplotlib Agg), for render() and notebooks."""

from __future__ import annotations

import warnings
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.backends import BackendFilter, backend_registry
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from mtsearch.config import EnvConfig
from mtsearch.env.batched import BatchedSearchEnv
from mtsearch.env.generator import base_layout, start_layout

AGENT_COLOURS = ("green", "red", "purple", "blue", "brown", "cyan", "magenta", "olive")
FOUND_COLOUR = "orange"
OBSTACLE_COLOUR = "0.6"


def agent_colour(i: int) -> str:
    return AGENT_COLOURS[i % len(AGENT_COLOURS)]


def draw_obstacles(ax, centres, radius: float) -> None:
    """SPEC §7's obstacles as grey discs."""
    for x, y in np.asarray(centres).reshape(-1, 2):
        ax.add_patch(Circle((x, y), radius, color=OBSTACLE_COLOUR, zorder=0))


def draw_target_tracks(ax, tracks) -> None:
    """Moving targets' paths [T, M, 2] (SPEC §7) as thin dotted lines."""
    tracks = np.asarray(tracks)
    for j in range(tracks.shape[1]):
        ax.plot(tracks[:, j, 0], tracks[:, j, 1], c="black", lw=0.6, ls=":", zorder=1)


def draw_area(
    ax,
    config: EnvConfig,
    agent_pos,
    target_pos,
    found=None,
    trails=None,
    title=None,
    obstacles=None,
    target_trails=None,
):
    """Agents as coloured dots, targets as black triangles (found ones orange), area m × n;
    obstacles as grey discs and the targets' tracks dotted when given (SPEC §7)."""
    target_pos = np.asarray(target_pos)
    found = np.zeros(len(target_pos), bool) if found is None else np.asarray(found, bool)
    if obstacles is not None:
        draw_obstacles(ax, obstacles, config.obstacle_radius)
    if target_trails is not None:
        draw_target_tracks(ax, target_trails)
    ax.scatter(*target_pos[~found].T, marker="^", c="black", s=40, label="target", zorder=2)
    if found.any():
        ax.scatter(*target_pos[found].T, marker="^", c=FOUND_COLOUR, s=40, label="found", zorder=2)
    if trails is not None:
        trails = np.asarray(trails)
        for i in range(trails.shape[1]):
            ax.plot(trails[:, i, 0], trails[:, i, 1], c=agent_colour(i), lw=1.0, zorder=1)
    for i, (x, y) in enumerate(np.asarray(agent_pos)):
        ax.scatter([x], [y], c=agent_colour(i), s=50, edgecolors="black", zorder=3)
    ax.set_xlim(0, config.width)
    ax.set_ylim(0, config.height)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    if title:
        ax.set_title(title)


def render_frame(
    config: EnvConfig, agent_pos, target_pos, found=None, trails=None, title=None, **beyond
):
    """One frame of an episode as an RGB uint8 array [H, W, 3] (Agg, no pyplot state);
    `beyond`: draw_area's obstacles and target_trails."""
    fig = Figure(figsize=(4, 4), dpi=100)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    draw_area(ax, config, agent_pos, target_pos, found, trails, title, **beyond)
    fig.tight_layout()
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def can_show() -> bool:
    """Whether pyplot's backend opens windows: with no display it resolves to Agg, which cannot."""
    return plt.get_backend().lower() in backend_registry.list_builtin(BackendFilter.INTERACTIVE)


class Window:
    """A pyplot window showing one frame after another (render_mode "human").

    Where pyplot cannot open a window (headless, or a non-interactive backend) show() warns
    once and draws nothing, so a script written for a desktop still runs on a server.
    """

    def __init__(self, fps: float) -> None:
        self.fps = fps
        self._fig: Figure | None = None
        self._warned = False

    def show(
        self,
        config: EnvConfig,
        agent_pos,
        target_pos,
        found=None,
        trails=None,
        title=None,
        **beyond,
    ):
        if not can_show():
            if not self._warned:
                self._warned = True
                warnings.warn(
                    f"render_mode 'human' draws nothing: matplotlib's backend "
                    f"{plt.get_backend()!r} opens no window (no display?); use 'rgb_array' "
                    "for frames",
                    RuntimeWarning,
                    stacklevel=3,
                )
            return
        if self._fig is None or not plt.fignum_exists(self._fig.number):
            self._fig = plt.figure(figsize=(5, 5))
            self._fig.show()
        fig = self._fig
        fig.clear()
        draw_area(fig.add_subplot(), config, agent_pos, target_pos, found, trails, title, **beyond)
        fig.canvas.draw_idle()
        # Runs the GUI's event loop for one frame's time, so the window repaints.
        fig.canvas.start_event_loop(1.0 / self.fps)

    def close(self) -> None:
        if self._fig is not None:
            plt.close(self._fig)
            self._fig = None

    def __getstate__(self) -> dict:
        # A pickled or copied env opens its own window, if it renders at all.
        return {"fps": self.fps, "_fig": None, "_warned": self._warned}


def odor_grid(config: EnvConfig, target=(0.0, 0.0), half_width=25.0, n=201):
    """Odor of one target (Eq. 5) on an n × n grid around it: (xs, ys, values)."""
    xs = np.linspace(target[0] - half_width, target[0] + half_width, n)
    ys = np.linspace(target[1] - half_width, target[1] + half_width, n)
    d = np.hypot(*np.meshgrid(xs - target[0], ys - target[1]))
    e, v = config.odor_edges, config.odor_values
    values = np.select([d <= e[0], d <= e[1], d <= e[2], d <= e[3]], [0.0, v[0], v[1], v[2]], 0.0)
    return xs, ys, values


def plot_odor_rings(ax, config: EnvConfig, half_width=25.0):
    """Odor rings of one target, with the detection radius R_v."""
    xs, ys, values = odor_grid(config, half_width=half_width)
    mesh = ax.pcolormesh(xs, ys, values, shading="auto", cmap="Greens")
    ax.add_patch(Circle((0, 0), config.detection_radius, fill=False, ls="--", color="black"))
    ax.scatter([0], [0], marker="^", c="black", s=60)
    ax.set_aspect("equal")
    ax.set_title("odor rings (Eq. 5), dashed: $R_v$")
    ax.figure.colorbar(mesh, ax=ax, label="odor")


def avoidance_field(config: EnvConfig, n=21):
    """Push on an agent at (x, y) from another at the origin (Eq. 3): (xs, ys, fx, fy)."""
    r = config.avoidance_distance
    xs = np.linspace(-r, r, n)
    gx, gy = np.meshgrid(xs, xs)
    d2 = gx**2 + gy**2
    gain = config.safe_distance * config.avoidance_factor * config.speed
    inside = (d2 > 0) & (d2 < r * r)
    safe = np.where(inside, d2, 1.0)
    fx = np.where(inside, gain * gx / safe, 0.0)
    fy = np.where(inside, gain * gy / safe, 0.0)
    return gx, gy, fx, fy


def plot_avoidance_field(ax, config: EnvConfig):
    """Avoidance push around an agent (Eq. 3-4), with R_s and D_a circles."""
    gx, gy, fx, fy = avoidance_field(config)
    ax.quiver(gx, gy, fx, fy, np.hypot(fx, fy), cmap="viridis")
    for radius, style in ((config.safe_distance, "-"), (config.avoidance_distance, "--")):
        ax.add_patch(Circle((0, 0), radius, fill=False, ls=style, color="black"))
    ax.scatter([0], [0], c=agent_colour(0), s=60, edgecolors="black")
    ax.set_aspect("equal")
    ax.set_title("avoidance push (Eq. 3); solid $R_s$, dashed $D_a$")


def plot_start_layouts(config: EnvConfig, seed: int = 0) -> Figure:
    """The two start layouts with the run's mode-0 target layout (paper Fig. 7)."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.5))
    targets = base_layout(config.replace(target_mode=0), seed)
    for ax, start in zip(axes, ("centralized", "distributed"), strict=True):
        cfg = config.replace(start=start)
        draw_area(ax, cfg, start_layout(cfg), targets, title=f"{start} start")
    fig.tight_layout()
    return fig


def random_episode(config: EnvConfig, seed: int = 0) -> dict[str, np.ndarray]:
    """One episode of uniformly random actions: positions [T+1, N, 2], targets, found, reward;
    with SPEC §7's task also target_positions [T+1, M, 2] and obstacles [K, 2]."""
    env = BatchedSearchEnv(config, 1, seed=seed)
    env.reset()
    rng = np.random.default_rng(seed)
    positions = [env.agent_pos[0].copy()]
    tracks = [env.target_pos[0].copy()]
    total = 0.0
    while not env.done[0]:
        _, reward, *_ = env.step(rng.integers(0, config.n_actions, (1, config.n_agents)))
        positions.append(env.agent_pos[0].copy())
        tracks.append(env.target_pos[0].copy())
        total += float(reward[0])
    episode = {
        "positions": np.stack(positions),
        "target_pos": env.target_pos[0].copy(),
        "found": env.found[0].copy(),
        "found_step": env.found_step[0].copy(),
        "reward": np.float64(total),
    }
    if config.beyond:
        episode["target_positions"] = np.stack(tracks)
        episode["obstacles"] = env.obstacles[0].copy()
    return episode


def plot_trajectory(ax, config: EnvConfig, episode: dict[str, np.ndarray], title=None):
    """An episode's paths, start points hollow, final positions filled (Figs. 13-14 style)."""
    pos = episode["positions"]
    draw_area(
        ax,
        config,
        pos[-1],
        episode["target_pos"],
        episode["found"],
        trails=pos,
        obstacles=episode.get("obstacles"),
        target_trails=episode.get("target_positions"),
    )
    for i, (x, y) in enumerate(pos[0]):
        ax.scatter([x], [y], facecolors="none", edgecolors=agent_colour(i), s=60, zorder=3)
    n_found = int(np.sum(episode["found"]))
    steps = len(pos) - 1
    ax.set_title(title or f"{n_found}/{len(episode['found'])} targets in {steps} steps")


def save_figure(fig: Figure, folder, name: str) -> Path:
    """Write fig as folder/name.png (folders created) and return the path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.png"
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path
