"""The decentralised law of El Kamel, Beji and Abichou (SyRoCo 2009), in numpy.

Every function is vectorised over ``n`` agents: poses are ``(n, 3)`` arrays of
``(rx, ry, theta)`` (metres, metres, radians), planar points and velocities are
``(n, 2)`` arrays (metres, metres per second).  Obstacles come as a list: their
centres are an ``(m, 2)`` array and their radii an ``(m,)`` array (metres); the
paper's case is ``m = 1``.  No ROS import here (DESIGN.md section 4).

The law, exactly as fixed in DESIGN.md section 1::

    q   = (rx + d cos(theta), ry + d sin(theta))            (eq. 3)
    e   = |q - C|^2 - l^2
    u_a = -k_a e (q - C)                                      (eq. 12)
    delta_j = max(| |q - O_j| - r_j |, eps)                   (eq. 26)
    nu  = k_nu e sum_j s_j / delta_j                          (eq. 29)
    u   = u_a + nu (q - C)^perp,  (a, b)^perp = (-b, a)       (eq. 27)
    v   = cos(theta) ux + sin(theta) uy                       (eq. 2)
    w   = (-sin(theta) ux + cos(theta) uy) / d

With several obstacles the regulator sums one paper term per obstacle; for one
obstacle it is the paper's eq. 29.  The tangential term never changes ``|q - C|``,
so Theorem 1 holds for any number of obstacles.

Beyond the paper (DESIGN.md section 5), each off by default: the ring-gap spacing term
(:mod:`.spacing`), the inter-robot safety filter (:mod:`.safety`, with :mod:`.neighbours`)
and the moving target's feed-forward (:mod:`.feedforward`).

One module per piece: :mod:`.geometry` (eqs. 2, 3, 13), :mod:`.attractive` (eq. 12),
:mod:`.regulator` (eqs. 26, 29), :mod:`.spacing`, :mod:`.safety`, :mod:`.feedforward`,
:mod:`.saturation`, :mod:`.params` (:class:`LawParams` and one block per new term) and
:mod:`.pipeline`, which chains them, one slot per term (:data:`TERMS`), for n agents
and for one.
"""
from .attractive import attractive_term
from .geometry import control_point, perp, radius_error, unicycle_mapping
from .params import LawParams, SafetyParams, SpacingParams, TargetMotion
from .pipeline import (
    ACTIVE, INACTIVE, INFEASIBLE, TERMS, LawTerms, Term, active_terms, command, control, control_one,
    control_one_status, control_status, terms_one, theorem_1_applies,
)
from .regulator import obstacle_distance, paper_side_sign, regulator, side_sign
from .saturation import saturate_planar, saturate_unicycle
from .spacing import ring_gaps

__all__ = [
    "LawParams",
    "SpacingParams",
    "SafetyParams",
    "TargetMotion",
    "Term",
    "TERMS",
    "active_terms",
    "theorem_1_applies",
    "control_status",
    "control_one_status",
    "ring_gaps",
    "INACTIVE",
    "ACTIVE",
    "INFEASIBLE",
    "control_point",
    "unicycle_mapping",
    "radius_error",
    "attractive_term",
    "obstacle_distance",
    "side_sign",
    "paper_side_sign",
    "regulator",
    "perp",
    "command",
    "saturate_planar",
    "saturate_unicycle",
    "control",
    "control_one",
    "LawTerms",
    "terms_one",
]
