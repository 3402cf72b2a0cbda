"""The law's parameters (:class:`LawParams`).  numpy only."""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

__all__ = ['LawParams']


@dataclass(frozen=True, eq=False)
class LawParams:
    """Everything an agent needs to compute its command (no other agent's data).

    Units: metres, seconds, radians.  ``obstacle_centers`` is ``(m, 2)``,
    ``obstacle_radii`` is ``(m,)``.  Validation lives in :mod:`formation_ros.core.schema`.
    Two are equal when every field is (arrays compared element-wise).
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
        return all(np.array_equal(getattr(self, f.name), getattr(other, f.name)) for f in fields(self))

    __hash__ = None

    def same_geometry(self, other: "LawParams") -> bool:
        """Same target, obstacle centres and control-point offset: the side signs still hold."""
        return (np.array_equal(self.target, other.target)
                and np.array_equal(self.obstacle_centers, other.obstacle_centers)
                and self.control_point_offset == other.control_point_offset)
