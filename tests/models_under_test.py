"""Every dynamics model, each with states to test it at: parametrise a test over
`MODEL_CASES` and a new model is checked for free."""

from __future__ import annotations

import numpy as np

from factors.bullet import BulletDynamics, BulletSimulator, BulletWorld
from factors.bounce import Bounce
from factors.dynamics import ConstantDisplacement, LinearFlight, constant_velocity
from factors.spin import SpinningBall

G3 = (0.0, 0.0, -9.81)
G2 = (0.0, -9.81)


def _cases():
    # (id, model, state, dt): dt chosen for flight only, through bounces, and backwards
    flying3 = np.array([0.3, -0.2, 3.0, 1.5, 0.4, 2.0])
    flying2 = np.array([0.3, 2.0, 1.5, 1.0])
    # a table-tennis ball with topspin, 28 cm over a table, 1.2 m from its far end
    spinning3 = np.array([0.0, 1.2, 0.3, 0.2, -5.0, 1.0, 120.0, -180.0, 30.0])
    # 5 cm above the floor of normal (0.08, 1) (contact height 0.2 along it), landing
    normal = np.array([0.08, 1.0]) / np.hypot(0.08, 1.0)
    landing2 = np.r_[0.3 * np.array([normal[1], -normal[0]]) + 0.25 * normal,
                     1.2 * np.array([normal[1], -normal[0]]) - 0.3 * normal]
    return [
        ("cd-3d", ConstantDisplacement(3), np.array([1.0, 2.0, 3.0]), 0.1),
        ("cv-2d", constant_velocity(2), flying2, 0.1),
        ("cv-3d", constant_velocity(3), flying3, -0.2),
        ("ballistic-3d", LinearFlight(G3), flying3, 0.1),
        ("ballistic-damped-2d", LinearFlight(G2, damping=0.3), flying2, 0.25),
        ("bounce-flight-3d", Bounce(G3, 0.0, 0.5, 0.8), flying3, 0.05),
        ("bounce-contact-3d", Bounce(G3, 0.0, 0.5, 0.8), flying3, 1.2),
        ("bounce-two-contacts-2d", Bounce(G2, 0.0, 0.2, 0.9), flying2, 2.0),
        ("bounce-backwards-3d", Bounce(G3, 0.0, 0.5, 0.8, damping=0.2), flying3, -0.9),
        ("bounce-damped-contact-2d", Bounce(G2, 0.0, 0.2, 0.7, damping=0.4), flying2, 1.3),
        # quadratic drag: integrated flight, event-exact contacts, a tilted floor
        ("ballistic-drag-3d", Bounce(G3, None, 0.0, 1.0, drag=0.15, name="ballistic"), flying3, 0.4),
        ("bounce-drag-contact-3d", Bounce(G3, 0.0, 0.5, 0.8, drag=0.1), flying3, 1.2),
        ("bounce-drag-backwards-2d", Bounce(G2, 0.0, 0.2, 0.9, damping=0.1, drag=0.2), flying2, -1.1),
        ("bounce-tilted-contact-3d", Bounce(G3, 0.0, 0.5, 0.8, floor_normal=(0.1, -0.05, 1.0)),
         flying3, 1.2),
        ("bounce-tilted-drag-2d", Bounce(G2, 0.0, 0.2, 0.8, drag=0.1, floor_normal=(0.08, 1.0)),
         flying2, 1.4),
        # landing on a tilted floor, coming to rest and rolling down it (a solid ball), in
        # closed form and integrated (a state resting on the floor is a kink: lifted, it
        # flies; so the cases start above it)
        ("bounce-tilted-rolls-2d", Bounce(G2, 0.0, 0.2, 0.3, floor_normal=(0.08, 1.0),
                                          inertia=0.4, rest_speed=0.5), landing2, 1.5),
        ("bounce-tilted-rolls-drag-2d", Bounce(G2, 0.0, 0.2, 0.3, floor_normal=(0.08, 1.0),
                                               inertia=0.4, drag=0.1, rest_speed=0.5),
         landing2, 1.5),
        # friction at a bounce as tangential restitution, in closed form and integrated
        ("bounce-tangential-3d", Bounce(G3, 0.0, 0.5, 0.8, tangential_restitution=0.7), flying3, 1.2),
        ("bounce-tangential-drag-2d", Bounce(G2, 0.0, 0.2, 0.9, drag=0.1, tangential_restitution=0.8),
         flying2, -1.3),
        # Magnus lift from a constant spin, with drag
        ("bounce-magnus-contact-3d", Bounce(G3, 0.0, 0.5, 0.8, drag=0.1, spin=(5.0, -20.0, 8.0),
                                            magnus=0.01), flying3, 1.2),
        ("ballistic-magnus-2d", Bounce(G2, None, 0.0, 1.0, spin=(30.0,), magnus=0.01,
                                       name="ballistic"), flying2, -0.6),
        # a spinning ball bouncing with friction (its spin in the state): in flight with drag
        # and lift, through a sliding bounce, and through one that ends rolling
        ("spin-flight-3d", spinning(0.25), spinning3, 0.05),
        ("spin-sliding-bounce-3d", spinning(0.05), spinning3, 0.31),
        ("spin-rolling-bounce-3d", spinning(0.9), spinning3, 0.31),
        # the simulator, where its map is smooth: in flight (contacts: tests/factors/test_bullet.py)
        ("bullet-flight-3d", bullet(G3, 0.0, 0.5, 0.8), flying3, 0.05),
        ("bullet-flight-2d", bullet(G2, None, 0.2, 0.8), flying2, 0.3),
    ]


def spinning(friction: float) -> SpinningBall:
    return SpinningBall(G3, 0.0, 0.02, 0.9, friction, drag=0.15, magnus=2e-3, inertia=2.0 / 3.0)


def bullet(gravity, floor_height, radius, restitution, **world) -> BulletDynamics:
    return BulletDynamics(BulletSimulator(BulletWorld(gravity, floor_height, radius,
                                                      restitution=restitution, **world)))


MODEL_CASES = _cases()
MODEL_IDS = [case[0] for case in MODEL_CASES]
