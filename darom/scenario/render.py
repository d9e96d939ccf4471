"""Top-down RGB frames of the on-ramp road, rasterised with numpy (no GUI, no matplotlib).

The background (asphalt, lane borders) is rasterised once from the lane shapes
of the ``.net.xml``; each frame copies it and stamps the vehicles as
axis-aligned boxes (length 5 m back from the front bumper, width 1.8 m). The x
axis is scaled by ``px_per_m``; the y axis by ``lane_px`` pixels per lane width
(3.2 m), so the frame stays readable for a 600 m long, 20 m wide road. Colours:
ego red, aggressive drivers orange, cooperative cyan, others white.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Any, Sequence

import numpy as np

from darom.spec import LANE_WIDTH, VEHICLE_LENGTH

VEHICLE_WIDTH = 1.8  # m
COLOURS = {
    "background": (34, 102, 34), "asphalt": (70, 70, 70), "border": (230, 230, 230),
    "ego": (230, 30, 30), "aggressive": (255, 150, 20), "cooperative": (40, 200, 230), "other": (245, 245, 245),
}
X_RANGE = (40.0, 640.0)  # m, the part of the road drawn
Y_RANGE = (-13.0, 18.5)  # m


def lane_shapes(net_file: str) -> list[tuple[np.ndarray, float]]:
    """(shape (k, 2) in m, width in m) of every non-internal lane of a SUMO network file."""
    out = []
    for lane in ET.parse(net_file).getroot().iter("lane"):
        if lane.get("id", "").startswith(":"):
            continue
        pts = np.array([[float(c) for c in p.split(",")[:2]] for p in lane.get("shape").split()])
        out.append((pts, float(lane.get("width", LANE_WIDTH))))
    return out


def vehicles_from_sumo(ls: Any) -> list[tuple[float, float, str]]:
    """(x, y, kind) of every vehicle in a running libsumo simulation, the ego excluded.

    Only used for rendering: one query per vehicle, which the step loop never does.
    """
    from darom.scenario.demand import EGO_ID

    kinds = {"f_1": "aggressive", "f_2": "cooperative"}
    out = []
    for vid in ls.vehicle.getIDList():
        if vid == EGO_ID:
            continue
        x, y = ls.vehicle.getPosition(vid)
        out.append((x, y, kinds.get(vid.split(".", 1)[0], "other")))
    return out


class RoadRenderer:
    """Rasterises the road once and draws vehicles on copies of it.

    :param net_file: the SUMO ``.net.xml``
    :param px_per_m: pixels per metre along x
    :param lane_px: pixels per lane width (3.2 m) along y
    :param x_range: (min, max) x drawn (m)
    :param y_range: (min, max) y drawn (m)
    """

    def __init__(self, net_file: str, px_per_m: float = 2.0, lane_px: int = 10,
                 x_range: tuple[float, float] = X_RANGE, y_range: tuple[float, float] = Y_RANGE) -> None:
        if px_per_m <= 0 or lane_px <= 0:
            raise ValueError(f"px_per_m ({px_per_m}) and lane_px ({lane_px}) must be > 0")
        self.sx = float(px_per_m)
        self.sy = float(lane_px) / LANE_WIDTH
        self.x0, self.x1 = x_range
        self.y0, self.y1 = y_range
        self.width = int(round((self.x1 - self.x0) * self.sx))
        self.height = int(round((self.y1 - self.y0) * self.sy))
        self.background = self._rasterise(lane_shapes(net_file))

    def _grid(self) -> tuple[np.ndarray, np.ndarray]:
        xs = self.x0 + (np.arange(self.width) + 0.5) / self.sx
        ys = self.y1 - (np.arange(self.height) + 0.5) / self.sy  # row 0 = top = largest y
        return np.meshgrid(xs, ys)

    def _rasterise(self, lanes: Sequence[tuple[np.ndarray, float]]) -> np.ndarray:
        img = np.empty((self.height, self.width, 3), dtype=np.uint8)
        img[:] = COLOURS["background"]
        gx, gy = self._grid()
        dist = np.full(gx.shape, np.inf)
        border = np.zeros(gx.shape, dtype=bool)
        line = 0.5 / self.sy + 0.05  # m, half the border thickness (about one pixel)
        for pts, width in lanes:
            lane_dist = np.full(gx.shape, np.inf)
            for (ax, ay), (bx, by) in zip(pts[:-1], pts[1:]):
                dx, dy = bx - ax, by - ay
                t = ((gx - ax) * dx + (gy - ay) * dy) / max(dx * dx + dy * dy, 1e-12)
                d = np.hypot(gx - (ax + t * dx), gy - (ay + t * dy))  # perpendicular distance
                lane_dist = np.minimum(lane_dist, np.where((t >= 0.0) & (t <= 1.0), d, np.inf))
            dist = np.minimum(dist, lane_dist)
            border |= np.abs(lane_dist - width / 2) < line
        img[dist <= LANE_WIDTH / 2] = COLOURS["asphalt"]
        img[border & (dist <= LANE_WIDTH / 2 + line)] = COLOURS["border"]
        return img

    def _box(self, img: np.ndarray, x: float, y: float, colour: tuple[int, int, int]) -> None:
        c0 = int(np.floor((x - VEHICLE_LENGTH - self.x0) * self.sx))
        c1 = int(np.ceil((x - self.x0) * self.sx))
        r0 = int(np.floor((self.y1 - (y + VEHICLE_WIDTH / 2)) * self.sy))
        r1 = int(np.ceil((self.y1 - (y - VEHICLE_WIDTH / 2)) * self.sy))
        c0, c1 = max(c0, 0), min(c1, self.width)
        r0, r1 = max(r0, 0), min(r1, self.height)
        if c0 < c1 and r0 < r1:
            img[r0:r1, c0:c1] = colour

    def draw(self, vehicles: Sequence[tuple[float, float, str]], ego: Sequence[float] | None = None) -> np.ndarray:
        """One frame (H, W, 3) uint8.

        :param vehicles: (x, y, kind) front-bumper positions (m); kind a key of :data:`COLOURS`
        :param ego: the ego's front-bumper (x, y) (m), drawn last in red, or None
        """
        img = self.background.copy()
        for x, y, kind in vehicles:
            self._box(img, x, y, COLOURS.get(kind, COLOURS["other"]))
        if ego is not None:
            self._box(img, float(ego[0]), float(ego[1]), COLOURS["ego"])
        return img
