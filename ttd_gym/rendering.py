"""Top-down frames of a crowd-walking scene, drawn with matplotlib's Agg canvas.

:class:`CrowdRenderer` turns a :class:`Scene` (a plain snapshot of the simulation, no live objects)
into an ``(H, W, 3)`` uint8 RGB array. It never touches ``matplotlib.pyplot`` (no global figure
state, works headless) except in :meth:`CrowdRenderer.show`, which displays frames in a window for
``render_mode="human"`` when an interactive backend is available and does nothing otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ttd_gym.robot.gait import DOUBLE_SUPPORT, LEFT

__all__ = ["Scene", "CrowdRenderer"]

_AXES_BOX = (0.06, 0.08, 0.74, 0.84)  # axes position in the figure (left, bottom, width, height)
_NON_INTERACTIVE = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}


@dataclass(frozen=True, eq=False)
class Scene:
    """Everything one frame shows, at ``time`` (world frame, metres)."""

    time: float  # [s]
    com: np.ndarray  # (2,) CoM position
    feet: np.ndarray  # (2, 2) left, right foot centres
    stance: int  # LEFT, RIGHT or DOUBLE_SUPPORT
    robot_radius: float  # [m]
    fov_radius: float  # [m]
    cop_trail: np.ndarray  # (M, 2) CoP at past sampling instants
    footsteps: np.ndarray  # (F, 2) every foot placement so far (initial feet included)
    sole_size: tuple[float, float]  # [m]
    people: np.ndarray  # (Z, 2) true positions now
    people_velocities: np.ndarray  # (Z, 2) true velocities
    person_radius: float  # [m]
    zone_centres: np.ndarray  # (P, 2) danger zones perceived now, at the current time
    zone_radii: np.ndarray  # (P,)
    zone_velocities: np.ndarray  # (P, 2) estimated velocities
    plan_path: np.ndarray | None  # (S, 2) CoM path of the plan being followed, or None
    reference_velocity: np.ndarray  # (2,) [m/s]
    ttd: float  # [s] Time to Danger of the followed plan
    collision_count: int
    controller: str


class CrowdRenderer:
    """Draws :class:`Scene` frames of ``size`` pixels in a window following the robot."""

    def __init__(self, size: tuple[int, int] = (860, 540), behind: float = 4.0, ahead: float = 8.0) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.size = size
        self.behind = behind
        self.ahead = ahead
        dpi = 100
        self._figure = Figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
        self._canvas = FigureCanvasAgg(self._figure)
        self._axes = self._figure.add_axes(_AXES_BOX)
        self._window: object | None = None

    def draw(self, scene: Scene) -> np.ndarray:
        """The RGB frame (H, W, 3) uint8 of ``scene``."""
        from matplotlib.patches import Circle, Rectangle

        ax = self._axes
        ax.clear()
        cx, cy = float(scene.com[0]), float(scene.com[1])
        width = self.behind + self.ahead
        height = width * self.size[1] * _AXES_BOX[3] / (self.size[0] * _AXES_BOX[2])
        ax.set_xlim(cx - self.behind, cx + self.ahead)
        ax.set_ylim(cy - height / 2.0, cy + height / 2.0)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(True, color="0.9", linewidth=0.6, zorder=0)

        # Field of view.
        ax.add_patch(Circle((cx, cy), scene.fov_radius, facecolor="#e8f1fb", edgecolor="#6a9fd4",
                            linestyle="--", linewidth=1.0, zorder=1, label="field of view"))
        # Danger zones (estimated, now) and their estimated velocities.
        for k, (centre, radius) in enumerate(zip(scene.zone_centres, scene.zone_radii, strict=True)):
            ax.add_patch(Circle(tuple(centre), float(radius), facecolor="#f4a3a3", edgecolor="#c0392b",
                                alpha=0.45, linewidth=1.0, zorder=2, label="danger zone" if k == 0 else None))
            v = scene.zone_velocities[k]
            ax.arrow(centre[0], centre[1], v[0], v[1], width=0.02, head_width=0.12, color="#c0392b",
                     length_includes_head=True, zorder=5)
        # True people.
        for k, (p, v) in enumerate(zip(scene.people, scene.people_velocities, strict=True)):
            ax.add_patch(Circle(tuple(p), scene.person_radius, facecolor="none", edgecolor="0.25",
                                linewidth=1.3, zorder=4, label="person (true)" if k == 0 else None))
            ax.plot([p[0], p[0] + v[0]], [p[1], p[1] + v[1]], color="0.45", linewidth=0.8, zorder=4)
        # Footsteps so far and the current feet.
        sx, sy = scene.sole_size
        for k, f in enumerate(scene.footsteps):
            ax.add_patch(Rectangle((f[0] - sx / 2, f[1] - sy / 2), sx, sy, facecolor="none", edgecolor="#7f8c8d",
                                   linewidth=0.8, zorder=3, label="footsteps" if k == 0 else None))
        for side, f in enumerate(scene.feet):
            on = scene.stance == DOUBLE_SUPPORT or scene.stance == side
            ax.add_patch(Rectangle((f[0] - sx / 2, f[1] - sy / 2), sx, sy, zorder=6,
                                   facecolor="#2c3e50" if on else "#bdc3c7", edgecolor="#2c3e50", linewidth=1.0))
        # CoP trail and the plan's CoM path.
        if len(scene.cop_trail):
            ax.plot(scene.cop_trail[:, 0], scene.cop_trail[:, 1], color="#e67e22", linewidth=1.2, zorder=7,
                    label="CoP trail")
        if scene.plan_path is not None and len(scene.plan_path):
            ax.plot(scene.plan_path[:, 0], scene.plan_path[:, 1], color="#27ae60", linewidth=1.8,
                    linestyle="-", zorder=7, label="planned CoM")
        # The robot disc, centred on the CoM, with the reference velocity.
        ax.add_patch(Circle((cx, cy), scene.robot_radius, facecolor="#3498db", edgecolor="#1f5f8b", alpha=0.35,
                            linewidth=1.5, zorder=8, label="robot"))
        ax.plot([cx], [cy], marker="o", color="#1f5f8b", markersize=3, zorder=9)
        vr = scene.reference_velocity
        ax.arrow(cx, cy, vr[0], vr[1], width=0.025, head_width=0.12, color="#1f5f8b",
                 length_includes_head=True, zorder=9)

        ttd = "inf" if math.isinf(scene.ttd) else f"{scene.ttd:.2f} s"
        side = {LEFT: "left", DOUBLE_SUPPORT: "double"}.get(scene.stance, "right")
        ax.set_title(
            f"{scene.controller}  t = {scene.time:.1f} s   TTD = {ttd}   support = {side}   "
            f"collisions = {scene.collision_count}",
            fontsize=10,
        )
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, framealpha=0.9)
        self._canvas.draw()
        rgba = np.asarray(self._canvas.buffer_rgba())
        return np.array(rgba[..., :3], dtype=np.uint8)

    def show(self, frame: np.ndarray, fps: float) -> None:
        """Display ``frame`` in a window when the matplotlib backend is interactive; else nothing.

        Under a non-interactive backend (Agg, headless machines, CI) ``human`` mode draws frames but
        cannot show them; use ``render_mode="rgb_array"`` to get them.
        """
        import matplotlib

        if matplotlib.get_backend().lower() in _NON_INTERACTIVE:
            return
        import matplotlib.pyplot as plt

        if self._window is None:
            fig = plt.figure(figsize=(self.size[0] / 100, self.size[1] / 100))
            ax = fig.add_axes((0, 0, 1, 1))
            ax.axis("off")
            self._window = (fig, ax.imshow(frame))
        else:
            self._window[1].set_data(frame)  # type: ignore[index]
        plt.pause(1.0 / max(fps, 1e-3))

    def close(self) -> None:
        """Close the window, if one was opened."""
        if self._window is not None:
            import matplotlib.pyplot as plt

            plt.close(self._window[0])  # type: ignore[index]
            self._window = None
