"""The law's parameters: :class:`LawParams` (the paper's) holding one parameter block per
term beyond the paper (:class:`SpacingParams`, :class:`SafetyParams`, :class:`TargetMotion`).
numpy only."""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

__all__ = ['LawParams', 'SpacingParams', 'SafetyParams', 'TargetMotion']


@dataclass(frozen=True)
class SpacingParams:
    """The ring-gap spacing term (DESIGN.md section 5): ``nu += k_s (g+ - g-)``.

    ``k_s`` (1/s) >= 0; 0 switches the term off."""

    k_s: float = 0.0

    @property
    def active(self) -> bool:
        return self.k_s > 0.0


@dataclass(frozen=True)
class SafetyParams:
    """The decentralised inter-robot safety filter (a control barrier function).

    ``distance`` D (m) between control points, ``gamma`` (1/(m^4 s)) the gain of the cubic
    class-K function, ``sensing_radius`` (m): robots farther than this give no row;
    ``obstacles``: obstacle rows too, each kept ``obstacle_margin`` (m) beyond the circle."""

    enabled: bool = False
    distance: float = 0.0
    gamma: float = 100.0
    sensing_radius: float = 1.0
    obstacles: bool = False
    obstacle_margin: float = 0.0

    @property
    def active(self) -> bool:
        return self.enabled


@dataclass(frozen=True)
class TargetMotion:
    """A scripted target path: ``C(t) = C(0) + velocity t``, or piecewise linear through
    ``points`` reached at ``times`` (s, increasing, > 0; it stays at the last point).
    ``C(0)`` is :attr:`LawParams.target`.  ``feed_forward``: add ``C_dot`` to the command
    (DESIGN.md section 5).  Positions in m, velocities in m/s."""

    velocity: tuple[float, float] = (0.0, 0.0)
    times: tuple[float, ...] = ()
    points: tuple[tuple[float, float], ...] = ()
    feed_forward: bool = True

    @property
    def moving(self) -> bool:
        return bool(self.times) or self.velocity != (0.0, 0.0)

    def segments(self, start) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(t_k (m+1,), P_k (m+1, 2), V_k (m+1, 2))``: segment k starts at time t_k at
        P_k with velocity V_k (the last one: velocity 0 for waypoints)."""
        start = np.asarray(start, dtype=float).reshape(2)
        if not self.times:
            return np.zeros(1), start[None, :], np.array([self.velocity], dtype=float)
        t = np.concatenate(([0.0], np.asarray(self.times, dtype=float)))
        p = np.vstack((start, np.asarray(self.points, dtype=float).reshape(-1, 2)))
        v = np.zeros_like(p)
        v[:-1] = (p[1:] - p[:-1]) / (t[1:] - t[:-1])[:, None]
        return t, p, v

    def state(self, start, t) -> tuple[np.ndarray, np.ndarray]:
        """``(C(t), C_dot(t))`` for a time ``t`` (s) or an array of times ``(T,)``: shapes
        ``(2,)`` or ``(T, 2)``.  Right-continuous at the waypoints."""
        tk, pk, vk = self.segments(start)
        tt = np.asarray(t, dtype=float)
        k = np.clip(np.searchsorted(tk, tt, side="right") - 1, 0, len(tk) - 1)
        dt = (tt - tk[k])[..., None]
        return pk[k] + dt * vk[k], vk[k].copy()

    def max_speed(self, start) -> float:
        """The largest ``|C_dot|`` along the path (m/s)."""
        return float(np.max(np.hypot(*self.segments(start)[2].T)))


@dataclass(frozen=True, eq=False)
class LawParams:
    """Everything an agent needs to compute its command besides the poses.

    Units: metres, seconds, radians.  ``obstacle_centers`` is ``(m, 2)``,
    ``obstacle_radii`` is ``(m,)``.  The paper's law is the flat fields; each term beyond
    the paper has its own block (``spacing``, ``safety``, ``motion``), off by default.
    Validation lives in :mod:`formation_ros.core.schema`.  Two are equal when every
    field is (arrays compared element-wise).
    """

    target: np.ndarray
    circle_radius: float
    obstacle_centers: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    obstacle_radii: np.ndarray = field(default_factory=lambda: np.zeros(0))
    k_a: float = 1.0
    k_nu: float = 1.0
    control_point_offset: float = 0.1
    u_max: float = np.inf
    v_max: float = np.inf
    w_max: float = np.inf
    distance_epsilon: float = 1e-6
    spacing: SpacingParams = SpacingParams()
    safety: SafetyParams = SafetyParams()
    motion: TargetMotion = TargetMotion()

    def __post_init__(self) -> None:
        object.__setattr__(self, "target", np.asarray(self.target, dtype=float).reshape(2))
        object.__setattr__(
            self, "obstacle_centers", np.asarray(self.obstacle_centers, dtype=float).reshape(-1, 2)
        )
        object.__setattr__(
            self, "obstacle_radii", np.asarray(self.obstacle_radii, dtype=float).reshape(-1)
        )
        # plain-float copies for control_one
        object.__setattr__(self, "_target", tuple(float(c) for c in self.target))
        object.__setattr__(self, "_obstacles_list", [tuple(o) for o in self.obstacle_centers.tolist()])
        object.__setattr__(self, "_radii_list", self.obstacle_radii.tolist())

    def __eq__(self, other) -> bool:
        if not isinstance(other, LawParams):
            return NotImplemented
        return all(np.array_equal(getattr(self, f.name), getattr(other, f.name))
                   if isinstance(getattr(self, f.name), np.ndarray) else getattr(self, f.name) == getattr(other, f.name)
                   for f in fields(self))

    __hash__ = None

    def same_geometry(self, other: "LawParams") -> bool:
        """Same target, obstacle centres and control-point offset: the side signs still hold."""
        return (np.array_equal(self.target, other.target)
                and np.array_equal(self.obstacle_centers, other.obstacle_centers)
                and self.control_point_offset == other.control_point_offset)

    def target_state(self, t) -> tuple[np.ndarray, np.ndarray]:
        """``(C(t), C_dot(t))`` of the scripted path (see :class:`TargetMotion`)."""
        return self.motion.state(self.target, t)
