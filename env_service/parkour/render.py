"""Headless rgb_array rendering of a ParkourEnv with PIL.

The camera follows the head in both axes (it sits 4 m from the left edge and 2.7 m above the
bottom, as in the original), at SCALE pixels per metre. Drawn: sky, water, the ground and ceiling
as filled polygons with their surface lines, creepers, the start and finish flags, the lidar rays
(water hits blue, creeper hits green), the body parts (the head turning red as the body nears its
survival limit, as in the original), the grasp sensors (red, yellow while holding) and a ring at
each grasp joint's anchor.
"""

from __future__ import annotations


import numpy as np
from PIL import Image, ImageDraw

from env_service.constants import SCALE, TERRAIN_STEP, VIEWPORT_H, VIEWPORT_W
from env_service.parkour.constants import FINISH_X
from env_service.render import draw_body

SKY = (230, 230, 255)
WATER = (119, 172, 229)
GROUND = (102, 153, 76)
GROUND_EDGE = (76, 230, 76)
CEILING = (128, 128, 128)
CEILING_EDGE = (0, 64, 64)
CREEPER = (111, 128, 96)
CREEPER_EDGE = (70, 90, 60)
LIDAR = {0.0: (230, 40, 40), 1.0: (40, 160, 40), -1.0: (40, 80, 230)}
SENSOR_FREE, SENSOR_HOLDING = (230, 30, 30), (240, 220, 0)
FLAG = (230, 200, 0)


def render_frame(env) -> np.ndarray:
    img = Image.new("RGB", (VIEWPORT_W, VIEWPORT_H), SKY)
    walker, terrain = env.walker, env.terrain
    if walker is None or terrain is None:
        return np.asarray(img, dtype=np.uint8).copy()
    draw = ImageDraw.Draw(img)
    hx, hy = walker.head.position
    left = hx - VIEWPORT_W / SCALE / 5
    bottom = hy - VIEWPORT_H / SCALE / 5
    right, top = left + VIEWPORT_W / SCALE, bottom + VIEWPORT_H / SCALE

    def px(p):
        return ((p[0] - left) * SCALE, VIEWPORT_H - (p[1] - bottom) * SCALE)

    if terrain.water_y > bottom:
        draw.rectangle([px((max(left, terrain.xs[0]), min(top, terrain.water_y))),
                        px((min(right, terrain.xs[-1]), bottom))], fill=WATER)
    xs, ground, ceiling = terrain.xs, terrain.ground, terrain.ceiling
    below, above = bottom - 1.0, top + 1.0
    for i in range(len(xs) - 1):
        x0, x1 = xs[i], xs[i + 1]
        if x1 < left - 1.0 or x0 > right + 1.0:
            continue
        g0, g1, c0, c1 = ground[i], ground[i + 1], ceiling[i], ceiling[i + 1]
        draw.polygon([px((x0, g0)), px((x1, g1)), px((x1, below)), px((x0, below))], fill=GROUND)
        draw.line([px((x0, g0)), px((x1, g1))], fill=GROUND_EDGE, width=2)
        draw.polygon([px((x0, c0)), px((x1, c1)), px((x1, above)), px((x0, above))], fill=CEILING)
        draw.line([px((x0, c0)), px((x1, c1))], fill=CEILING_EDGE, width=2)
    for c in terrain.creepers:
        if c.x1 < left or c.x0 > right or c.y1 < bottom or c.y0 > top:
            continue
        draw.rectangle([px((c.x0, c.y1)), px((c.x1, c.y0))], fill=CREEPER, outline=CREEPER_EDGE)
    for x, colour in ((3 * TERRAIN_STEP, FLAG), (FINISH_X, (230, 60, 60))):
        if left <= x <= right:
            fx, fy = px((x, ground[round(x / TERRAIN_STEP)]))
            draw.line([(fx, fy), (fx, fy - 50)], fill=(40, 40, 40), width=2)
            draw.polygon([(fx, fy - 50), (fx + 25, fy - 44), (fx, fy - 38)], fill=colour)

    origin = (hx, hy)
    for end, kind in zip(env.lidar.endpoints(origin, env.lidar_fractions), env.lidar_types):
        draw.line([px(origin), px(end)], fill=LIDAR[kind], width=1)

    draw_body(draw, walker, px, head_redness=env.death_progress)
    if env.grasping is not None:
        for sensor in env.grasping.sensors:
            cx, cy = px(sensor.centre())
            r = sensor.shape.radius * SCALE
            colour = SENSOR_HOLDING if sensor.joint is not None else SENSOR_FREE
            draw.ellipse([cx - r, cy - r, cx + r, cy + r], fill=colour)
        for anchor in env.grasping.anchors():
            ax, ay = px(anchor)
            draw.ellipse([ax - 4, ay - 4, ax + 4, ay + 4], outline=(20, 20, 20), width=2)
    return np.asarray(img, dtype=np.uint8).copy()
