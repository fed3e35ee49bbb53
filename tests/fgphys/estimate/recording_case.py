"""A synthetic recording with a hand in it, for the segmentation and recording tests: held
still, pushed up, released, a flight to the floor, a bounce and a hop, a roll, picked up."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

G = np.array([0.0, 0.0, -9.81])
RADIUS = 0.045
RESTITUTION = 0.3


@dataclass(frozen=True)
class Recording:
    t_s: np.ndarray
    p_true: np.ndarray
    p_obs: np.ndarray
    release: int  # first time index in free flight
    landing: int  # first time index at or after the first impact
    settle: int  # first time index rolling on the floor
    pickup: int  # first time index in the hand again


def throw_recording(seed: int, sigma_m: float, rate_hz: float = 100.0) -> Recording:
    dt = 1.0 / rate_hz
    t_s = np.arange(0.0, 2.6, dt)
    p, v = np.array([0.0, 0.0, 0.8]), np.zeros(3)
    out = np.empty((len(t_s), 3))
    release = landing = settle = pickup = None
    t_push, t_release = 0.4, 0.55
    for k, t in enumerate(t_s):
        out[k] = p
        if t < t_push:
            a = np.zeros(3)  # held still
        elif t < t_release:
            a = np.array([4.0, 1.0, 20.0])  # the hand's push
        elif pickup is None and (settle is None or t < t_s[settle] + 0.5):
            a = G  # free: flight, bounce, roll
            release = k if release is None else release
        else:
            pickup = k if pickup is None else pickup
            a = np.array([0.0, 0.0, 15.0])  # lifted again
        p_next, v_next = p + v * dt + 0.5 * a * dt ** 2, v + a * dt
        if a is G and p_next[2] < RADIUS:  # the bounce, exactly: time to impact in the step
            tau = (-v[2] - np.sqrt(v[2] ** 2 + 2 * G[2] * (RADIUS - p[2]))) / G[2]
            v_hit = v + G * tau
            v_out = np.array([v_hit[0], v_hit[1], -RESTITUTION * v_hit[2]])
            landing = k + 1 if landing is None else landing
            if v_out[2] < 0.5:  # too slow to hop: it rolls
                v_out[2] = 0.0
                settle = k + 1 if settle is None else settle
                p_next = p + v * tau + 0.5 * G * tau ** 2 + v_out * (dt - tau)
                p_next[2] = RADIUS
                v_next = v_out
            else:
                rest = dt - tau
                p_next = p + v * tau + 0.5 * G * tau ** 2 + v_out * rest + 0.5 * G * rest ** 2
                v_next = v_out + G * rest
        elif a is G and settle is not None:
            p_next[2], v_next[2] = RADIUS, 0.0
        p, v = p_next, v_next
    rng = np.random.default_rng(seed)
    return Recording(t_s, out, out + rng.normal(0.0, sigma_m, out.shape),
                     release, landing, settle, pickup)
