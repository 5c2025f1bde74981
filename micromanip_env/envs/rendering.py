"""Pictures of a lattice configuration with pygame (the ``render`` extra).

The world frame has the substrate line at ``y = 0``. While it rests the object sits on it at
``θ = 0``; once lifted, the hand holds its centroid at a fixed height where neither the object
nor the fingers can reach the substrate while it turns (translations are free, DESIGN §2.5).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium.error import DependencyNotInstalled

from ..extras import install_hint, missing_extra_message
from ..geometry import rotation_matrix
from ..hand import N_FINGERS
from ..lattice import LatticeRules, LatticeState

__all__ = ["Renderer"]

INSTALL_HINT = install_hint("render")

BACKGROUND = (246, 246, 242)
SUBSTRATE = (150, 140, 125)
OBJECT_FILL = (196, 206, 222)
OBJECT_EDGE = (40, 52, 80)
GOAL_EDGE = (60, 170, 90)
FINGER_CONTACT = (200, 70, 50)
FINGER_FREE = (120, 120, 120)
PATH = (214, 39, 40)  #: the path of a moving finger
CONE_FILL = (240, 170, 40, 110)
CONE_EDGE = (170, 110, 20)
TEXT = (30, 30, 30)


def _import_pygame() -> Any:
    try:
        import pygame
    except ImportError as exc:
        raise DependencyNotInstalled(f"rendering MicroHand {missing_extra_message('pygame')}") from exc
    return pygame


class Renderer:
    """Draws configurations of one :class:`LatticeRules` model.

    :param rules: the lattice rules (model, park points).
    :param mode: ``"rgb_array"`` (draw off-screen, return pixels) or ``"human"`` (a window).
    :param fps: frame rate of the ``human`` window.
    :param size: side of the square picture, px.
    """

    def __init__(self, rules: LatticeRules, mode: str = "rgb_array", fps: int = 10, size: int = 600) -> None:
        if mode not in ("rgb_array", "human"):
            raise ValueError(f"mode must be 'rgb_array' or 'human', got {mode!r}")
        self.pygame = _import_pygame()
        self.rules = rules
        self.model = rules.model
        self.mode = mode
        self.fps = int(fps)
        self.size = int(size)
        r = self.model.params.finger_radius
        rho = self.model.rho
        self.extent = float(np.linalg.norm(rules.park_points, axis=1).max() + r)
        self.lift_height = self.extent + 0.05 * rho
        self.rest_offset = -self.model.obj.rest_line()
        self.scale = self.size / (2.3 * self.extent)  # px per µm
        self.origin = np.array([self.size / 2, self.size - 0.1 * self.extent * self.scale])
        force = np.abs(self.model.triangles[:, :, :2]).max()
        self.force_scale = 0.35 * rho / force if force > 0 else 0.0  # µm per µN
        self.window: Any = None
        self.clock: Any = None
        self.font: Any = None
        pg = self.pygame
        try:
            pg.font.init()
            self.font = pg.font.Font(None, max(14, self.size // 32))
        except (pg.error, ImportError, NotImplementedError):  # pragma: no cover - no SDL_ttf
            self.font = None

    # -- geometry ----------------------------------------------------------------------------
    def _pixels(self, world: np.ndarray) -> list[tuple[float, float]]:
        xy = np.atleast_2d(world)
        px = self.origin[0] + self.scale * xy[:, 0]
        py = self.origin[1] - self.scale * xy[:, 1]
        return list(zip(px.tolist(), py.tolist(), strict=True))

    def _pose(self, state: LatticeState) -> tuple[np.ndarray, np.ndarray]:
        """Rotation matrix and centroid position (world, µm) of the object."""
        if state.resting:
            return rotation_matrix(0.0), np.array([0.0, self.rest_offset])
        return rotation_matrix(state.theta), np.array([0.0, self.lift_height])

    # -- drawing -----------------------------------------------------------------------------
    def draw(self, state: LatticeState, theta_goal: float, cost: float = 0.0, steps: int = 0,
             path: np.ndarray | None = None, moving: tuple[int, np.ndarray] | None = None) -> np.ndarray | None:
        """Draw a configuration: pixels ``(size, size, 3)`` in ``rgb_array`` mode, else ``None``.

        :param state: the configuration.
        :param theta_goal: the goal orientation, rad (drawn as an outline).
        :param cost: the cost so far, µm.
        :param steps: the step count shown.
        :param path: an object-frame polyline ``(k, 2)`` (µm) drawn as the path of a moving
            finger (:meth:`LatticeRules.attach_path`, :meth:`LatticeRules.detach_path`).
        :param moving: ``(finger, object-frame centre)``: that finger drawn free at that centre,
            on its way along ``path``.
        """
        pg = self.pygame
        surface = pg.Surface((self.size, self.size))
        surface.fill(BACKGROUND)
        substrate_top = self.origin[1]
        pg.draw.rect(surface, SUBSTRATE, pg.Rect(0, int(substrate_top), self.size, self.size))
        rot, centre = self._pose(state)
        verts = self.model.obj.vertices
        goal_rot = rotation_matrix(theta_goal)
        goal_centre = np.array([0.0, self.lift_height])
        pg.draw.polygon(surface, GOAL_EDGE, self._pixels(verts @ goal_rot.T + goal_centre), width=2)
        body = self._pixels(verts @ rot.T + centre)
        pg.draw.polygon(surface, OBJECT_FILL, body)
        pg.draw.polygon(surface, OBJECT_EDGE, body, width=2)
        self._draw_dial(surface, centre, state.theta, theta_goal)
        self._draw_cones(surface, state, rot, centre)
        if path is not None and len(path) > 1:
            pg.draw.lines(surface, PATH, False, self._pixels(np.asarray(path) @ rot.T + centre), width=2)
        self._draw_fingers(surface, state, rot, centre, moving)
        self._draw_text(surface, state, theta_goal, cost, steps)
        if self.mode == "human":
            self._show(surface)
            return None
        return np.transpose(np.array(pg.surfarray.pixels3d(surface)), (1, 0, 2)).copy()

    def _draw_dial(self, surface: Any, centre: np.ndarray, theta: float, theta_goal: float) -> None:
        pg = self.pygame
        reach = 0.5 * self.model.rho
        for angle, colour in ((theta_goal, GOAL_EDGE), (theta, OBJECT_EDGE)):
            tip = centre + reach * np.array([math.cos(angle), math.sin(angle)])
            a, b = self._pixels(np.vstack([centre, tip]))
            pg.draw.line(surface, colour, a, b, width=3)
        pg.draw.circle(surface, OBJECT_EDGE, self._pixels(centre)[0], 3)

    def _draw_cones(self, surface: Any, state: LatticeState, rot: np.ndarray, centre: np.ndarray) -> None:
        """Each contact's force triangle (friction cone with its apex shifted outward by the
        pull-off force) drawn at the contact point."""
        pg = self.pygame
        overlay = pg.Surface((self.size, self.size), pg.SRCALPHA)
        points = self.model.samples.points
        for j in state.contacts:
            if j is None:
                continue
            tri = points[j] + self.force_scale * self.model.triangles[j, :, :2]
            world = tri @ rot.T + centre
            pixels = self._pixels(world)
            pg.draw.polygon(overlay, CONE_FILL, pixels)
            pg.draw.polygon(overlay, CONE_EDGE, pixels, width=1)
        surface.blit(overlay, (0, 0))

    def _draw_fingers(self, surface: Any, state: LatticeState, rot: np.ndarray, centre: np.ndarray,
                      moving: tuple[int, np.ndarray] | None = None) -> None:
        pg = self.pygame
        radius = max(2, round(self.model.params.finger_radius * self.scale))
        local = self.rules.finger_positions(state)
        contacts = list(state.contacts)
        if moving is not None:
            local[moving[0]] = moving[1]
            contacts[moving[0]] = None
        world = local @ rot.T + centre
        for f, (xy, j) in enumerate(zip(self._pixels(world), contacts, strict=True)):
            if j is None:
                pg.draw.circle(surface, FINGER_FREE, xy, radius, width=2)
            else:
                pg.draw.circle(surface, FINGER_CONTACT, xy, radius)
            if self.font is not None:
                label = self.font.render(str(f), True, TEXT)
                surface.blit(label, (xy[0] + radius + 2, xy[1] - radius - 2))
        assert len(world) == N_FINGERS

    def _draw_text(self, surface: Any, state: LatticeState, theta_goal: float, cost: float, steps: int) -> None:
        if self.font is None:
            return
        lines = [
            f"{self.model.obj.name}   step {steps}   {'resting' if state.resting else 'held'}",
            f"θ = {math.degrees(state.theta):7.2f}°   goal = {math.degrees(theta_goal):7.2f}°",
            f"cost = {cost:8.2f} µm",
        ]
        y = 6
        for text in lines:
            surface.blit(self.font.render(text, True, TEXT), (8, y))
            y += self.font.get_linesize()

    def _show(self, surface: Any) -> None:
        pg = self.pygame
        if self.window is None:
            pg.display.init()
            pg.display.set_caption("MicroHand")
            self.window = pg.display.set_mode((self.size, self.size))
            self.clock = pg.time.Clock()
        pg.event.pump()
        self.window.blit(surface, (0, 0))
        pg.display.flip()
        self.clock.tick(self.fps)

    def close(self) -> None:
        """Close the window (``human`` mode)."""
        if self.window is not None:
            self.pygame.display.quit()
            self.window = None
