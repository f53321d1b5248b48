"""The motion-primitive library (Sec. IV-B): Dubins paths from the robot to endpoints on a circle.

The library is built once in the robot's own frame (pose (0, 0, 0)) and placed at any pose by a
rotation and a translation; the SE kernel's invariance under both is what lets the planner
precompute each primitive's own kernel block once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from stmcts.dubins import DubinsPath, shortest_path
from stmcts.kernels import se_kernel

if TYPE_CHECKING:  # a sibling layer: a land is only read through hits(), index(), clearance and grid
    from stmcts.world.land import Land

#: Slack [m] for the rounding of a placement: a placed point lies within reach + PLACE_SLACK of
#: the pose.
PLACE_SLACK = 1e-9


def endpoint_angles(count: int, divisions: int) -> np.ndarray:
    """The `count` endpoint bearings [rad] closest to straight ahead among `divisions` bearings
    that evenly divide the circle; the rest (those behind the robot) are dropped.

    An odd count includes straight ahead; an even count is offset by half a division so the fan
    stays symmetric. The bearing straight behind is never used.
    """
    if not 1 <= count < divisions:
        raise ValueError(f"primitives.count must be in [1, divisions={divisions}), got {count}")
    step = 2.0 * np.pi / divisions
    half = (count - 1) / 2.0
    return step * (np.arange(count) - half)


@dataclass(frozen=True)
class PrimitiveLibrary:
    """K primitives in the robot frame.

    Attributes
    ----------
    paths: the K Dubins paths from (0, 0, 0).
    points: (K, M, 2) sample points [m] of each path, the start excluded (it was sampled by the
        previous action) and the end included; rows beyond a path's own count repeat its end.
    counts: (K,) number of sample points per path, M = counts.max().
    ends: (K, 3) end poses (dx, dy, dheading).
    """

    paths: tuple[DubinsPath, ...]
    points: np.ndarray
    counts: np.ndarray
    ends: np.ndarray

    @property
    def size(self) -> int:
        return len(self.paths)

    @classmethod
    def build(
        cls, count: int = 11, radius: float = 2.5, turning_radius: float = 0.5, sample_spacing: float = 0.5,
        divisions: int = 16,
    ) -> PrimitiveLibrary:
        for name, value in (("radius", radius), ("turning_radius", turning_radius), ("sample_spacing", sample_spacing)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"primitives.{name} must be a finite number > 0, got {value}")
        paths, pts = [], []
        for a in endpoint_angles(count, divisions):
            path = shortest_path((0.0, 0.0, 0.0), (radius * np.cos(a), radius * np.sin(a), a), turning_radius)
            paths.append(path)
            pts.append(path.sample(sample_spacing)[1:, :2])
        counts = np.array([p.shape[0] for p in pts])
        M = int(counts.max())
        points = np.stack([np.vstack([p, np.repeat(p[-1:], M - p.shape[0], axis=0)]) for p in pts])
        ends = np.array([p.end() for p in paths])
        ends[:, 2] = (ends[:, 2] + np.pi) % (2 * np.pi) - np.pi
        return cls(tuple(paths), points, counts, ends)

    # -------------------------------------------------------------------------------------------
    def kernel_blocks(self, lengthscale: float, signal_var: float) -> tuple[np.ndarray, np.ndarray]:
        """The SE kernel's prior blocks, which only see distances, so the same at every pose:
        K(X_k, X_k) (K, M, M) of each primitive, and pairs (K_b, M, K_a, M), K(X_b, X_a) with
        primitive a placed at the end of b. Read-only; kept for the last hyperparameters asked
        for (fixed for a whole mission by default)."""
        key = (lengthscale, signal_var)
        if self._kernel_memo.get("key") != key:
            K, M, _ = self.points.shape
            blocks = np.stack([se_kernel(p, p, lengthscale, signal_var) for p in self.points])
            after = np.stack([self.place_points(end) for end in self.ends])  # (K_b, K_a, M, 2)
            flat = se_kernel(self.points.reshape(-1, 2), after.reshape(-1, 2), lengthscale, signal_var)
            pairs = flat.reshape(K, M, K, K, M)[np.arange(K), :, np.arange(K)]
            blocks.flags.writeable = pairs.flags.writeable = False
            self._kernel_memo.update(key=key, blocks=(blocks, pairs))
        return self._kernel_memo["blocks"]

    @cached_property
    def _kernel_memo(self) -> dict:
        return {}

    @cached_property
    def _complex(self) -> np.ndarray:
        """(K, M) sample points as x + iy."""
        return self.points[..., 0] + 1j * self.points[..., 1]

    @cached_property
    def reach(self) -> float:
        """Largest distance [m] of any sample point from the primitives' start."""
        return float(np.max(np.hypot(self.points[..., 0], self.points[..., 1])))

    def place_points(self, pose: np.ndarray, k: int | None = None) -> np.ndarray:
        """World sample points of primitive k at pose: (counts[k], 2); of all: (K, M, 2)."""
        x, y, th = pose
        # as complex numbers, placing is one product and one sum: z_world = z_local e^{iθ} + t
        turn, shift = complex(math.cos(th), math.sin(th)), complex(x, y)
        if k is None:
            z = self._complex * turn + shift
            return z.view(np.float64).reshape(self.points.shape)
        z = self._complex[k, : self.counts[k]] * turn + shift
        return z.view(np.float64).reshape(-1, 2)

    def end_pose(self, pose: np.ndarray, k: int) -> np.ndarray:
        """(3,) pose after executing primitive k from pose, heading wrapped to (−π, π]."""
        x, y, th = pose
        dx, dy, dth = self.ends[k]
        c, s = math.cos(th), math.sin(th)
        h = (th + dth + math.pi) % (2 * math.pi) - math.pi
        return np.array([x + c * dx - s * dy, y + s * dx + c * dy, h])

    def all_inside(self, pose: np.ndarray, lo: float, hi: float, land: Land | None = None) -> bool:
        """True if every primitive from pose certainly stays inside [lo, hi]² (pose at least
        :attr:`reach` from every edge, plus PLACE_SLACK) and off land (:meth:`land_clearance`
        exceeded at the pose's cell); False means: check with :meth:`valid`."""
        r = self.reach + PLACE_SLACK
        if not (lo + r <= pose[0] <= hi - r and lo + r <= pose[1] <= hi - r):
            return False
        return land is None or bool(land.clearance[land.index(pose[:2])] > self.land_clearance(land))

    def land_clearance(self, land: Land) -> float:
        """The ``land.clearance`` [m] above which, at the cell nearest the pose, every primitive
        from the pose stays off land. A sample point lies within reach + PLACE_SLACK of the
        pose; clamping both to the grid's square brings them no farther apart, and each
        nearest-cell look-up moves a point by at most half a cell's diagonal, so the point's
        cell lies within reach + √2 spacing (plus the slack) of the pose's cell."""
        return self.reach + PLACE_SLACK + math.sqrt(2.0) * land.grid.spacing

    def valid(self, pose: np.ndarray, lo: float, hi: float, land: Land | None = None) -> np.ndarray:
        """(K,) bool: primitives whose every sample point stays inside [lo, hi]² and (with a
        land) off land."""
        return inside(self.place_points(pose), lo, hi, land)


def inside(points: np.ndarray, lo: float, hi: float, land: Land | None = None) -> np.ndarray:
    """(K,) bool: placed primitives (K, M, 2) whose every point lies in [lo, hi]² and (with a
    land) on no land cell (``land.hits``)."""
    ok = np.all((points >= lo) & (points <= hi), axis=(1, 2))
    if land is not None:
        ok &= ~land.hits(points).any(axis=1)
    return ok
