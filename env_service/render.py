"""Headless rgb_array rendering of a StumpTracksEnv with PIL.

The view is VIEWPORT_W x VIEWPORT_H pixels at SCALE pixels per metre, scrolled so the head sits
at a fifth of the width. It draws the sky, the ground, the stumps, the finish line, the lidar
rays and every walker polygon (filled with its part colour, outlined darker).
"""

from __future__ import annotations

import math

import numpy as np
from PIL import Image, ImageDraw

from env_service import lidar
from env_service.constants import FINISH_X, SCALE, TERRAIN_HEIGHT, VIEWPORT_H, VIEWPORT_W
from env_service.terrain import ground_polygon, stump_polygon

SKY = (215, 230, 245)
GROUND = (102, 153, 76)
GROUND_EDGE = (76, 204, 76)
STUMP = (153, 120, 90)
STUMP_EDGE = (90, 70, 50)
LIDAR = (230, 40, 40)
FLAG = (230, 200, 0)


def render_frame(env) -> np.ndarray:
    img = Image.new("RGB", (VIEWPORT_W, VIEWPORT_H), SKY)
    draw = ImageDraw.Draw(img)
    walker = env.walker
    if walker is None:
        return np.asarray(img, dtype=np.uint8).copy()
    scroll = walker.head.position.x - VIEWPORT_W / SCALE / 5
    view_lo, view_hi = scroll - 1.0, scroll + VIEWPORT_W / SCALE + 1.0

    def px(p):
        return ((p[0] - scroll) * SCALE, VIEWPORT_H - p[1] * SCALE)

    draw.polygon([px(p) for p in ground_polygon()], fill=GROUND)
    ground_y = px((0.0, TERRAIN_HEIGHT))[1]
    draw.line([(0, ground_y), (VIEWPORT_W, ground_y)], fill=GROUND_EDGE, width=2)
    for s in env.stumps:
        if s.x + s.width < view_lo or s.x > view_hi:
            continue
        draw.polygon([px(p) for p in stump_polygon(s)], fill=STUMP, outline=STUMP_EDGE)
    fx, fy = px((FINISH_X, TERRAIN_HEIGHT))
    draw.line([(fx, fy), (fx, fy - 50)], fill=(40, 40, 40), width=2)
    draw.polygon([(fx, fy - 50), (fx + 25, fy - 44), (fx, fy - 38)], fill=FLAG)

    origin = tuple(walker.head.position)
    for end in lidar.endpoints(origin, env._lidar):
        draw.line([px(origin), px(end)], fill=LIDAR, width=1)

    draw_body(draw, walker, px)
    return np.asarray(img, dtype=np.uint8).copy()


def draw_body(draw: ImageDraw.ImageDraw, walker, px, head_redness: float = 0.0) -> None:
    """Every part polygon of ``walker``, filled with its colour and outlined darker; ``px`` maps
    world points to pixels. Limbs first, then the critical parts (hull, head) on top, as the
    original draws them; ``head_redness`` in [0, 1] turns the head towards red."""
    for part in sorted(walker.spec.parts, key=lambda p: p.critical):
        body = walker.bodies[part.name]
        x0, y0 = body.position
        c, s = math.cos(body.angle), math.sin(body.angle)
        colour = part.color
        if part.name == walker.spec.head and head_redness > 0.0:
            colour = tuple(round(v + head_redness * (r - v)) for v, r in zip(colour, (255, 0, 0)))
        edge = tuple(max(0, v - 60) for v in colour)
        for poly in part.polygons:
            pts = [px((x0 + c * vx - s * vy, y0 + s * vx + c * vy)) for vx, vy in poly]
            draw.polygon(pts, fill=colour, outline=edge)
