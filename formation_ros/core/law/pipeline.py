"""The law as a chain of terms, one slot per term, for n agents (:func:`control`) and for
one agent in plain floats (:func:`control_one`, the agent node's hot path).

Each slot is a :class:`Term`: its name, its scenario keys (in
:mod:`formation_ros.core.schema`), when it is active, whether it is *tangential* (adds
only along ``(q - C)^perp``) and whether it keeps Theorem 1 exact, and two forms of the
same arithmetic: ``vector(step, p)`` on a :class:`Step` of n agents that all see each
other, and ``one(step, p)`` on a :class:`StepOne` of one agent that knows the others
it hears.  :data:`TERMS`, in the order they are applied::

    attractive    u  = -k_a e (q - C)                                   (eq. 12)
    regulator     u += nu (q - C)^perp,  nu = k_nu e sum_j s_j / delta_j  (eqs. 26, 29, 27)
    spacing       u += k_s (g+ - g-) (q - C)^perp                        (DESIGN.md 5)
    safety        u  = argmin |u' - u|^2 s.t. the barrier rows          (DESIGN.md 5)
    target        C_dot fed forward: u = C_dot + f u                      (DESIGN.md 5)
    saturation    |u| <= u_max, |v| <= v_max, |w| <= w_max by a positive factor, then eq. 2

With every term beyond the paper off (the default) the arithmetic is the paper's, in
the same order as before the terms existed.  Both forms compute the plain formulas
first; where those overflow (a non-finite command, or a nonzero ``u`` that came out as
``(0, 0)``) they fall back to :func:`~.scaled.control_scaled`, the paper's law in scaled
form, right for any finite input (the terms beyond the paper are left out for that
command: they have no scaled form).  The safety filter comes just before the
saturation, which stays last.  A new term is a module in this package, a :class:`Term`
in :data:`TERMS` and its keys in the schema.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .attractive import attractive_term
from .feedforward import fit_feed_forward, saturate_feed_forward, saturate_feed_forward_one
from .geometry import control_point, perp, radius_error, unicycle_mapping
from .params import LawParams
from .regulator import obstacle_distance, regulator
from .safety import ACTIVE, INACTIVE, INFEASIBLE, safety_filter, safety_filter_one
from .saturation import saturate_planar, saturate_unicycle
from .scaled import control_scaled
from .spacing import spacing_term, spacing_term_one

__all__ = ['Term', 'TERMS', 'Step', 'StepOne', 'active_terms', 'theorem_1_applies', 'command', 'control',
           'control_status', 'control_one', 'control_one_status', 'INACTIVE', 'ACTIVE', 'INFEASIBLE', 'LawTerms',
           'terms_one']


class Step:
    """What the slots pass on for ``n`` agents: poses ``(n, 3)``, control points ``q``,
    target ``C (2,)``, ``dq = q - C``, ``e``, the command ``u (n, 2)`` being built, the
    side signs, the target velocity to feed forward ``ff (2,)`` or ``None``, and the
    safety filter's status per agent."""

    __slots__ = ("poses", "q", "C", "dq", "e", "u", "sign", "ff", "status", "vw", "_perp")

    def __init__(self, poses, q, C, l, sign, ff):
        self.poses, self.q, self.C, self.sign, self.ff = poses, q, C, sign, ff
        self.dq = q - C
        self.e = radius_error(q, C, l)  # eq. 13
        self.u = None  # the command being built (m/s)
        self.status = None  # the safety filter's, when it runs
        self.vw = None  # the saturation's output
        self._perp = None

    @property
    def perp_dq(self):
        if self._perp is None:
            self._perp = perp(self.dq)
        return self._perp


class StepOne:
    """:class:`Step` for one agent, plain floats: its index ``i`` among the robots, the
    others it knows ``(j, qx_j, qy_j)`` sorted by ``j``."""

    __slots__ = ("x", "y", "theta", "i", "c", "s", "qx", "qy", "cx", "cy", "dx", "dy", "e", "ux", "uy", "sign",
                 "others", "ffx", "ffy", "ff", "status", "terms")


@dataclass(frozen=True)
class Term:
    """One slot of the law (see the module docstring)."""

    name: str
    formula: str
    keys: tuple[str, ...]
    tangential: bool
    active: Callable[[LawParams], bool]
    keeps_theorem_1: Callable[[LawParams], bool]
    vector: Callable[[Step, LawParams], None]
    one: Callable[[StepOne, LawParams], None]


# -- the slots ---------------------------------------------------------------------------------

def _attractive(st: Step, p: LawParams) -> None:
    st.u = attractive_term(st.dq, st.e, p.k_a)


def _attractive_one(st: StepOne, p: LawParams) -> None:
    st.ux, st.uy = -p.k_a * st.e * st.dx, -p.k_a * st.e * st.dy  # eq. 12


def _regulator(st: Step, p: LawParams) -> None:
    delta = obstacle_distance(st.q, p.obstacle_centers, p.obstacle_radii, p.distance_epsilon)
    nu = regulator(st.e, delta, st.sign, p.k_nu)
    st.u = st.u + nu[:, None] * st.perp_dq


def _regulator_one(st: StepOne, p: LawParams) -> None:
    acc = 0.0
    qx, qy = st.qx, st.qy
    deltas = [] if st.terms is not None else None
    for (ox, oy), r, sj in zip(p._obstacles_list, p._radii_list, st.sign):
        delta = max(abs(math.hypot(qx - ox, qy - oy) - r), p.distance_epsilon)  # eq. 26
        acc += sj / delta
        if deltas is not None:
            deltas.append(delta)
    nu = p.k_nu * st.e * acc  # eq. 29
    if deltas is not None:
        st.terms.update(delta=tuple(deltas), nu=nu)
    st.ux, st.uy = st.ux - nu * st.dy, st.uy + nu * st.dx  # eq. 27


def _spacing(st: Step, p: LawParams) -> None:
    nu = spacing_term(st.dq, p.spacing.k_s)
    st.u = st.u + nu[:, None] * st.perp_dq


def _spacing_one(st: StepOne, p: LawParams) -> None:
    nu = spacing_term_one(st.i, st.dx, st.dy, st.others, st.cx, st.cy, p.spacing.k_s)
    st.ux, st.uy = st.ux - nu * st.dy, st.uy + nu * st.dx


def _safety(st: Step, p: LawParams) -> None:
    st.u, st.status = safety_filter(st.q, st.u, p.safety, p.obstacle_centers, p.obstacle_radii, st.ff)


def _safety_one(st: StepOne, p: LawParams) -> None:
    st.ux, st.uy, st.status = safety_filter_one(st.qx, st.qy, st.ux, st.uy, st.others, p.safety,
                                                p._obstacles_list, p._radii_list, st.ffx, st.ffy)


def _nothing(st, p) -> None:
    """The target term acts through the saturation (``ff``), set up before the slots run."""


def _saturation(st: Step, p: LawParams) -> None:
    d = p.control_point_offset
    theta = st.poses[:, 2]
    with np.errstate(over="ignore", invalid="ignore", under="ignore"):
        if st.ff is None:
            u = saturate_planar(st.u, p.u_max)
            v, w = unicycle_mapping(theta, u, d)
            v, w = saturate_unicycle(v, w, p.v_max, p.w_max)
        else:
            v, w = saturate_feed_forward(theta, st.u, st.ff, d, p.u_max, p.v_max, p.w_max)
        overflowed = ~(np.isfinite(v) & np.isfinite(w)) | ((v == 0.0) & (w == 0.0) & (st.u != 0.0).any(axis=1))
    if overflowed.any():  # the plain formulas overflowed: the paper's law in scaled form
        v, w = v.copy(), w.copy()
        for i in np.flatnonzero(overflowed):
            v[i], w[i] = control_scaled(*st.poses[i].tolist(), st.sign[i].tolist(), p)
    if st.status is not None:
        brake = st.status == INFEASIBLE
        if brake.any():
            v, w = np.where(brake, 0.0, v), np.where(brake, 0.0, w)
    st.vw = (v, w)


def _saturation_one(st: StepOne, p: LawParams) -> None:
    d = p.control_point_offset
    c, s, ux, uy = st.c, st.s, st.ux, st.uy
    norm = math.hypot(ux, uy)
    if st.terms is not None:
        st.terms.update(u_norm=norm, f=1.0)
    if st.status == INFEASIBLE:
        st.ux, st.uy = 0.0, 0.0  # brake
        return
    u0 = ux != 0.0 or uy != 0.0
    if st.ff:
        v, w = saturate_feed_forward_one(c, s, ux, uy, st.ffx, st.ffy, d, p.u_max, p.v_max, p.w_max)
    else:
        if norm > p.u_max:  # saturation 1
            ux, uy = ux * (p.u_max / norm), uy * (p.u_max / norm)
        v, w = c * ux + s * uy, (c * uy - s * ux) / d  # eq. 2
        f = 1.0  # saturation 2
        if abs(v) > 0.0:
            f = min(f, p.v_max / abs(v))
        if abs(w) > 0.0:
            f = min(f, p.w_max / abs(w))
        v, w = f * v, f * w
        if st.terms is not None:
            st.terms["f"] = f
    if not (math.isfinite(v) and math.isfinite(w)) or (u0 and v == 0.0 and w == 0.0):
        v, w = control_scaled(st.x, st.y, st.theta, st.sign, p)  # the plain formulas overflowed
    st.ux, st.uy = v, w


_ALWAYS = lambda p: True  # noqa: E731

#: The slots, in the order they are applied.
TERMS: tuple[Term, ...] = (
    Term("attractive", "u = -k_a e (q - C)  (eq. 12)", ("k_a", "target", "circle_radius"), False,
         _ALWAYS, _ALWAYS, _attractive, _attractive_one),
    Term("regulator", "u += nu (q - C)^perp, nu = k_nu e sum_j s_j / delta_j  (eqs. 26, 27, 29)",
         ("k_nu", "obstacles.x", "obstacles.y", "obstacles.radius", "distance_epsilon"), True,
         lambda p: p.obstacle_radii.size > 0, _ALWAYS, _regulator, _regulator_one),
    Term("spacing", "u += k_s (g+ - g-) (q - C)^perp", ("k_s",), True,
         lambda p: p.spacing.active, _ALWAYS, _spacing, _spacing_one),
    Term("safety", "u = argmin |u' - u|^2, -2 (q_i - q_j).u' <= (gamma/2) h_ij^3 (+ obstacle rows)",
         ("safety.enabled", "safety.distance", "safety.gamma", "safety.sensing_radius", "safety.obstacles",
          "safety.obstacle_margin"), False,
         lambda p: p.safety.active, lambda p: False, _safety, _safety_one),
    Term("target", "u = C_dot + f u (only the feedback saturated)",
         ("target_motion.velocity", "target_motion.times", "target_motion.x", "target_motion.y",
          "target_motion.feed_forward"), False,
         lambda p: p.motion.moving, lambda p: p.motion.feed_forward, _nothing, _nothing),
    Term("saturation", "|u| <= u_max, f = min(1, v_max/|v|, w_max/|w|) then eq. 2",
         ("u_max", "v_max", "w_max", "control_point_offset"), False,
         _ALWAYS, _ALWAYS, _saturation, _saturation_one),
)


def active_terms(p: LawParams) -> tuple[Term, ...]:
    """The slots that act with ``p`` (computed once per parameter set)."""
    got = p.__dict__.get("_active_terms")
    if got is None:
        got = tuple(t for t in TERMS if t.active(p))
        object.__setattr__(p, "_active_terms", got)
    return got


def theorem_1_applies(p: LawParams) -> tuple[bool, list[str]]:
    """``(holds exactly, the active terms that break it)``: Theorem 1 (every ``|e_i|``
    non-increasing) is claimed only when every active term keeps it."""
    bad = [t.name for t in active_terms(p) if not t.keeps_theorem_1(p)]
    return not bad, bad


def _step(poses, sign, p, target, target_velocity) -> Step:
    d = p.control_point_offset
    q = control_point(poses, d)
    C = p.target if target is None else np.asarray(target, dtype=float).reshape(2)
    ff = None
    if target_velocity is not None and p.motion.feed_forward:
        fx, fy, _ = fit_feed_forward(float(target_velocity[0]), float(target_velocity[1]), p.u_max, p.v_max,
                                     p.w_max, d)
        ff = np.array([fx, fy])
    return Step(poses, q, C, p.circle_radius, sign, ff)


def command(q: np.ndarray, sign: np.ndarray, p: LawParams, target=None) -> np.ndarray:
    """The tangential and attractive slots (eq. 27, plus the spacing term when on): ``u``
    (m/s) before the safety filter and the saturation, ``(n, 2)``."""
    C = p.target if target is None else np.asarray(target, dtype=float).reshape(2)
    st = Step(None, q, C, p.circle_radius, sign, None)
    for t in active_terms(p):
        if t.name in ("safety", "target", "saturation"):
            continue
        t.vector(st, p)
    return st.u


def control_status(poses: np.ndarray, sign: np.ndarray, p: LawParams, target=None, target_velocity=None):
    """:func:`control` and the safety filter's status per agent: ``(v, w, status (n,))``
    (:data:`INACTIVE`, :data:`ACTIVE`, :data:`INFEASIBLE`; all inactive with the filter off)."""
    poses = np.asarray(poses, dtype=float)
    with np.errstate(over="ignore", invalid="ignore", under="ignore"):  # overflow: see _saturation
        st = _step(poses, sign, p, target, target_velocity)
        for t in active_terms(p):
            t.vector(st, p)
    v, w = st.vw
    status = st.status if st.status is not None else np.zeros(poses.shape[0], dtype=np.int8)
    return v, w, status


def control(poses: np.ndarray, sign: np.ndarray, p: LawParams, target=None,
            target_velocity=None) -> tuple[np.ndarray, np.ndarray]:
    """The whole law for ``n`` agents that all see each other: poses ``(n, 3)`` ->
    ``(v, w)`` (m/s, rad/s), saturated.

    ``sign`` is :func:`side_sign` of the agents' first control points, ``(n, m)``.
    ``target`` is C (default ``p.target``); ``target_velocity`` is ``C_dot`` (m/s), fed
    forward when given and ``p.motion.feed_forward``.
    """
    v, w, _ = control_status(poses, sign, p, target, target_velocity)
    return v, w


def control_one_status(x: float, y: float, theta: float, sign, p: LawParams, i: int = 0, others=(),
                       target=None, target_velocity=None, terms: dict | None = None
                       ) -> tuple[float, float, float, float, int]:
    """:func:`control_one` and the safety filter's status. ``terms``, when given, receives
    the intermediate terms (``e``, ``delta``, ``nu``, ``u_norm``, ``f``: see :class:`LawTerms`)."""
    st = StepOne()
    st.terms = terms
    if terms is not None:
        terms.update(delta=(), nu=0.0)
    st.x, st.y, st.theta = x, y, theta
    d = p.control_point_offset
    st.c, st.s = c, s = math.cos(theta), math.sin(theta)
    st.qx, st.qy = qx, qy = x + d * c, y + d * s  # eq. 3
    if target is None:
        cx, cy = p._target
    else:
        cx, cy = target
    st.cx, st.cy = cx, cy
    st.dx, st.dy = dx, dy = qx - cx, qy - cy
    st.e = dx * dx + dy * dy - p.circle_radius * p.circle_radius  # eq. 13
    st.sign, st.i, st.others = sign, i, others
    st.status = INACTIVE
    st.ff = target_velocity is not None and p.motion.feed_forward
    st.ffx = st.ffy = 0.0
    if st.ff:
        st.ffx, st.ffy, _ = fit_feed_forward(float(target_velocity[0]), float(target_velocity[1]), p.u_max,
                                             p.v_max, p.w_max, d)
    for t in active_terms(p):
        t.one(st, p)
    if terms is not None:
        terms.update(e=st.e, target=(cx, cy))
    return st.ux, st.uy, qx, qy, st.status


def control_one(x: float, y: float, theta: float, sign, p: LawParams, i: int = 0, others=(),
                target=None, target_velocity=None) -> tuple[float, float, float, float]:
    """:func:`control` for a single agent in plain floats: the agent node's hot path.

    Returns ``(v, w, qx, qy)``: the saturated command (m/s, rad/s) and the control point (m).

    The same slots, step by step, about eight times faster than numpy on one agent; the
    tests hold it equal to :func:`control` to 1e-12 over random states, term by term.
    ``sign`` is the agent's ``(m,)`` row of :func:`side_sign`; ``i`` its index among the
    robots and ``others`` the ``(j, qx_j, qy_j)`` control points of the robots it knows,
    sorted by ``j`` (spacing and safety use them); ``target``/``target_velocity`` as
    for :func:`control`.
    """
    return control_one_status(x, y, theta, sign, p, i, others, target, target_velocity)[:4]


@dataclass(frozen=True)
class LawTerms:
    """Every term of the law for one agent at one pose (what its diagnostics show).

    ``q`` control point (m), ``e`` radius error (m^2), ``delta`` distance to each obstacle
    circle (m, eq. 26), ``nu`` regulator (1/s, eq. 29), ``u_norm`` = norm(u) before the
    saturations (m/s; after the spacing term and the safety filter when they are on),
    ``planar_saturated``: norm(u) > u_max scaled u down, ``unicycle_factor``: the factor
    f <= 1 of saturation 2 (1 = it did not act, or a moving target's feed-forward
    saturation did the scaling), ``v``, ``w``: the command sent (m/s, rad/s), ``safety``:
    the safety filter's status (:data:`INACTIVE`, :data:`ACTIVE`, :data:`INFEASIBLE`),
    ``target``: the target C the law used (m; a live target's latest position)."""

    q: tuple[float, float]
    e: float
    delta: tuple[float, ...]
    nu: float
    u_norm: float
    planar_saturated: bool
    unicycle_factor: float
    v: float
    w: float
    safety: int = INACTIVE
    target: tuple[float, float] | None = None

    @property
    def saturation(self) -> str:
        """Which saturation acted: ``none``, ``u_max``, ``v_max/w_max`` or both."""
        acted = (["u_max"] if self.planar_saturated else []) + (["v_max/w_max"] if self.unicycle_factor < 1.0 else [])
        return ", ".join(acted) or "none"


def terms_one(x: float, y: float, theta: float, sign, p: LawParams, i: int = 0, others=(), target=None,
              target_velocity=None) -> LawTerms:
    """:class:`LawTerms` of one agent: :func:`control_one` with its intermediate terms
    (tested against the vectorised functions); arguments as for :func:`control_one`."""
    t: dict = {}
    v, w, qx, qy, status = control_one_status(x, y, theta, sign, p, i, others, target, target_velocity, t)
    return LawTerms(q=(float(qx), float(qy)), e=float(t["e"]), delta=tuple(float(d) for d in t["delta"]),
                    nu=float(t["nu"]), u_norm=float(t["u_norm"]), planar_saturated=bool(t["u_norm"] > p.u_max),
                    unicycle_factor=float(t["f"]), v=float(v), w=float(w), safety=int(status),
                    target=(float(t["target"][0]), float(t["target"][1])))
