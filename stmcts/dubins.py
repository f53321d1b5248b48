"""Dubins shortest paths: the six words LSL, RSR, LSR, RSL, RLR, LRL (Dubins 1957).

Poses are (x [m], y [m], heading [rad]). A path is three segments of types L (left turn at
the minimum radius), R (right turn) or S (straight). Segment lengths come from the closed forms
of Shkel & Lumelsky (2001) in the frame where the start lies at the origin and the goal on the
x-axis; every candidate is then integrated forward in closed form and kept only if it reaches
the goal, so the solver can never return a path that ends somewhere else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

WORDS = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")
_TWO_PI = 2.0 * math.pi
_ENDPOINT_TOL = 1e-6  # relative to max(1, turning radius)


def _mod2pi(a: float) -> float:
    return a % _TWO_PI


def _segment_lengths(word: str, alpha: float, beta: float, d: float) -> list[tuple[float, float, float]]:
    """Normalised segment lengths (t, p, q) of one word; a CCC word has two branches."""
    sa, sb, ca, cb = math.sin(alpha), math.sin(beta), math.cos(alpha), math.cos(beta)
    cab = math.cos(alpha - beta)
    out: list[tuple[float, float, float]] = []
    if word == "LSL":
        p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sa - sb)
        if p2 >= 0.0:
            phi = math.atan2(cb - ca, d + sa - sb)
            out.append((_mod2pi(phi - alpha), math.sqrt(p2), _mod2pi(beta - phi)))
    elif word == "RSR":
        p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sb - sa)
        if p2 >= 0.0:
            phi = math.atan2(ca - cb, d - sa + sb)
            out.append((_mod2pi(alpha - phi), math.sqrt(p2), _mod2pi(phi - beta)))
    elif word == "LSR":
        p2 = -2.0 + d * d + 2.0 * cab + 2.0 * d * (sa + sb)
        if p2 >= 0.0:
            p = math.sqrt(p2)
            phi = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
            out.append((_mod2pi(phi - alpha), p, _mod2pi(phi - beta)))
    elif word == "RSL":
        p2 = d * d - 2.0 + 2.0 * cab - 2.0 * d * (sa + sb)
        if p2 >= 0.0:
            p = math.sqrt(p2)
            phi = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
            out.append((_mod2pi(alpha - phi), p, _mod2pi(beta - phi)))
    elif word == "RLR":
        c = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sa - sb)) / 8.0
        if abs(c) <= 1.0:
            phi = math.atan2(ca - cb, d - sa + sb)
            for p in (_mod2pi(_TWO_PI - math.acos(c)), math.acos(c)):
                t = _mod2pi(alpha - phi + p / 2.0)
                out.append((t, p, _mod2pi(alpha - beta - t + p)))
    elif word == "LRL":
        c = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sb - sa)) / 8.0
        if abs(c) <= 1.0:
            phi = math.atan2(ca - cb, d + sa - sb)
            for p in (_mod2pi(_TWO_PI - math.acos(c)), math.acos(c)):
                t = _mod2pi(-alpha - phi + p / 2.0)
                out.append((t, p, _mod2pi(beta - alpha - t + p)))
    else:
        raise ValueError(f"unknown Dubins word {word!r}; allowed: {', '.join(WORDS)}")
    return out


def _advance(pose: np.ndarray, kind: str, s: np.ndarray, radius: float) -> np.ndarray:
    """Poses (len(s), 3) after moving s [m] along one segment of type kind from pose (3,)."""
    x, y, th = pose
    s = np.asarray(s, dtype=float)
    if kind == "S":
        return np.column_stack([x + s * np.cos(th), y + s * np.sin(th), np.full_like(s, th)])
    sign = 1.0 if kind == "L" else -1.0
    th1 = th + sign * s / radius
    return np.column_stack(
        [x + sign * radius * (np.sin(th1) - np.sin(th)), y - sign * radius * (np.cos(th1) - np.cos(th)), th1]
    )


@dataclass(frozen=True)
class DubinsPath:
    """A Dubins path: start pose, word, segment lengths [m] and turning radius [m]."""

    start: tuple[float, float, float]
    word: str
    segments: tuple[float, float, float]
    turning_radius: float

    @property
    def length(self) -> float:
        return float(sum(self.segments))

    def poses_at(self, s: np.ndarray) -> np.ndarray:
        """Poses (len(s), 3) at arc lengths s [m] (clipped to [0, length])."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        out = np.empty((s.size, 3))
        pose = np.asarray(self.start, dtype=float)
        offset = 0.0
        for kind, seg in zip(self.word, self.segments):
            mask = (s >= offset) & (s <= offset + seg)
            out[mask] = _advance(pose, kind, s[mask] - offset, self.turning_radius)
            pose = _advance(pose, kind, np.array([seg]), self.turning_radius)[0]
            offset += seg
        return out

    def end(self) -> np.ndarray:
        """(3,) end pose."""
        pose = np.asarray(self.start, dtype=float)
        for kind, seg in zip(self.word, self.segments):
            pose = _advance(pose, kind, np.array([seg]), self.turning_radius)[0]
        return pose

    def sample(self, step: float) -> np.ndarray:
        """Poses (n, 3) every `step` metres of arc length, both ends included."""
        if not step > 0:
            raise ValueError(f"step must be > 0, got {step}")
        L = self.length
        s = np.arange(0.0, L, step)
        if s.size == 0 or L - s[-1] > 1e-9 * max(1.0, L):
            s = np.append(s, L)
        else:
            s[-1] = L
        if s.size == 1:  # zero-length path: start and end coincide, still report both
            s = np.array([0.0, L])
        return self.poses_at(s)


def _angle_diff(a: float, b: float) -> float:
    return abs((a - b + math.pi) % _TWO_PI - math.pi)


def all_paths(start, goal, turning_radius: float) -> list[DubinsPath]:
    """Every candidate path from start to goal that reaches the goal, over the six words."""
    if not turning_radius > 0:
        raise ValueError(f"turning_radius must be > 0, got {turning_radius}")
    x0, y0, th0 = (float(v) for v in start)
    x1, y1, th1 = (float(v) for v in goal)
    dx, dy = x1 - x0, y1 - y0
    d = math.hypot(dx, dy) / turning_radius
    phi = math.atan2(dy, dx) if d > 0 else 0.0
    alpha, beta = _mod2pi(th0 - phi), _mod2pi(th1 - phi)
    goal_arr = np.array([x1, y1, th1])
    tol = _ENDPOINT_TOL * max(1.0, turning_radius)
    paths = []
    for word in WORDS:
        for t, p, q in _segment_lengths(word, alpha, beta, d):
            path = DubinsPath((x0, y0, th0), word, (t * turning_radius, p * turning_radius, q * turning_radius), turning_radius)
            e = path.end()
            if math.hypot(e[0] - goal_arr[0], e[1] - goal_arr[1]) <= tol and _angle_diff(e[2], th1) <= 1e-6:
                paths.append(path)
    return paths


def shortest_path(start, goal, turning_radius: float) -> DubinsPath:
    """The shortest Dubins path from start (x, y, heading) to goal with the given radius [m]."""
    paths = all_paths(start, goal, turning_radius)
    if not paths:  # cannot happen for finite input: some word always connects two poses
        raise RuntimeError(f"no Dubins path from {tuple(start)} to {tuple(goal)}")
    return min(paths, key=lambda p: p.length)
