"""Physical and geometric constants shared by the Stump Tracks environment and its bodies.

Units: the simulation works in metres, kilograms and seconds. SCALE (30) is the original
pixels-per-metre factor; it only appears as a divisor where the original formulas use it
(reward shaping, velocity normalisation) and as the renderer's zoom.
"""

import math

FPS = 50
DT = 1.0 / FPS
SCALE = 30.0
GRAVITY = -10.0

# pymunk solver settings. Measured on classic_bipedal (limp fall, random actions): 2 substeps x
# 20 iterations let the pivots open by ~4 cm under the hull's impact and the error correction
# then threw the walker back up (+40 J); 8 x 25 keeps pivot errors near 1 cm, limit overshoot
# near 0.02 rad, no rebound, at ~13k steps/s (physics is not the bottleneck). The stiffer joint
# bias pow(0.5, 60) gave more rebound here than Chipmunk's default pow(0.9, 60), kept below.
SUBSTEPS = 8
ITERATIONS = 25
COLLISION_SLOP = 0.005  # metres; pymunk's default (0.1) is meant for pixel units
JOINT_ERROR_BIAS = math.pow(1.0 - 0.1, 60)

VIEWPORT_W = 600
VIEWPORT_H = 400

TERRAIN_STEP = 14 / SCALE
TERRAIN_LENGTH = 200  # in steps
TERRAIN_HEIGHT = VIEWPORT_H / SCALE / 4  # y of the flat ground surface
TERRAIN_STARTPAD = 20  # in steps
TERRAIN_END = 10  # steps before the track's end where the finish line sits
GROUND_FRICTION = 2.5

TRACK_END_X = TERRAIN_LENGTH * TERRAIN_STEP
STARTPAD_END_X = TERRAIN_STARTPAD * TERRAIN_STEP
FINISH_X = (TERRAIN_LENGTH - TERRAIN_END) * TERRAIN_STEP
SPAWN_X = STARTPAD_END_X / 2

N_LIDARS = 10
LIDAR_RANGE = 160 / SCALE
LIDAR_SPREAD = 1.5  # radians from straight down (ray 0) towards ahead

MAX_EPISODE_STEPS = 2000
INITIAL_RANDOM = 5.0  # newtons of random horizontal push on the head at spawn (for one step)
FALL_REWARD = -100.0
TORQUE_PENALTY = 0.00035

# Collision filtering: walker parts only touch the terrain, never each other.
CAT_TERRAIN = 0b01
CAT_WALKER = 0b10
COLLTYPE_TERRAIN = 1
COLLTYPE_PART_BASE = 100  # part i of a walker gets collision type COLLTYPE_PART_BASE + i
