"""Scores of a run from its arrays, and the paper's claims as PASS/FAIL.  numpy only, no ROS.

Inputs are what :func:`formation_ros.core.simulation.simulate` returns (or what a recorded
run is turned into): ``times (T,)`` in s and control points ``(T, n, 2)`` in m; with a
moving target, its position at each sample.

A claim is made only where it applies: Theorem 1 when every active term of the law keeps
it (with the safety filter on: over the periods where a robot's filter did not act),
Corollary 1 only for the paper's law on a fixed target (the spacing term and the filter
move robots around C by design), ``min_separation`` when ``claims.min_separation > 0``,
``spacing`` when ``k_s > 0``.  What is not claimed is said, with the reason
(:attr:`Report.not_claimed`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

from .law import ACTIVE, INFEASIBLE, LawParams, control_point, control_status, ring_gaps, side_sign
from .law import theorem_1_applies

__all__ = ["RobotScore", "Report", "score", "score_poses", "filter_status_of", "separations", "angular_gaps",
           "hold_allowance", "listed", "LYAPUNOV_TOLERANCE", "NUMBER_WIDTH", "NAME_WIDTH", "END_CLAIMS"]

#: Allowed growth of |e_i| between two samples (m^2), relative to the largest |e_i|:
#: floating-point noise, not a property of the law.
LYAPUNOV_TOLERANCE = 1e-9


@dataclass(frozen=True)
class RobotScore:
    """One robot's metrics (m, s).  ``nonfinite_at``: the first time (s) at which its
    control point is not finite (NaN or infinite), ``None`` when it always is; a figure
    computed from such a trajectory is not finite either, and every claim on it fails."""

    name: str
    clearances: tuple[float, ...]  # minimum over time of |q - O_j| - r_j, one per obstacle
    final_radius_error: float  # | |q(T) - C| - l |
    convergence_time: float | None  # first time after which the radius error stays < tolerance
    side_changes: int  # sign changes of the side of the line C-O_j, summed over obstacles
    lyapunov_nonincreasing: bool  # |e_i| never increased (over the periods it is claimed for)
    nonfinite_at: float | None = None
    lyapunov_finite: bool = True  # |e_i| could be compared at every sample
    min_separation: float = math.inf  # minimum over time of the distance to any other robot's control point
    nearest: str = ""  # the robot it came closest to
    filter_active: int = 0  # control steps at which the safety filter changed its command
    filter_infeasible: int = 0  # control steps at which the filter found no safe command (braked)

    @property
    def min_clearance(self) -> float:
        return min(self.clearances) if self.clearances else math.inf

    @property
    def finite(self) -> bool:
        """Every figure of this robot is a finite number."""
        return (self.nonfinite_at is None and self.lyapunov_finite
                and math.isfinite(self.final_radius_error) and all(math.isfinite(c) for c in self.clearances))


#: The most characters a number takes in a table or a claim line: a figure that would take
#: more in its fixed-point form (1e308 m as 309 digits) is written in exponent form.
NUMBER_WIDTH = 12
#: The most characters of a robot's name in the table's first column (longer names are cut
#: and end in "~"; the claims and ``--json`` name it whole).
NAME_WIDTH = 24


def _fmt(x: float, spec: str) -> str:
    """``x`` formatted with ``spec``, or in exponent form when that is wider than
    :data:`NUMBER_WIDTH`; "non-finite" for NaN and infinities."""
    if not math.isfinite(x):
        return "non-finite"
    text = format(x, spec)
    return text if len(text) <= NUMBER_WIDTH else format(x, ".3e")


def listed(items: list[str], most: int = 3) -> str:
    """``items`` joined by "; ", at most ``most`` of them then how many more: a line that
    stays short whatever the robot count."""
    return "; ".join(items[:most]) + (f"; and {len(items) - most} more" if len(items) > most else "")


def _name(name: str, width: int) -> str:
    return name if len(name) <= width else name[:width - 1] + "~"


@dataclass(frozen=True)
class Report:
    """Per-robot scores and the claims; ``to_dict()`` is the ``--json`` shape."""

    robots: tuple[RobotScore, ...]
    claims: dict = field(default_factory=dict)
    not_claimed: dict = field(default_factory=dict)  # claim name -> why it does not apply
    final_gaps: tuple[float, ...] = ()  # deg: each robot's final gap to the next one counter-clockwise
    spacing_time: float | None = None  # s: from then on every gap within the spacing tolerance of 360/N
    spacing_tolerance: float = 1.0  # deg
    filter_on: bool = False

    @property
    def gap_spread(self) -> float:
        """Largest minus smallest final angular gap (deg); 0 with fewer than two robots."""
        return max(self.final_gaps) - min(self.final_gaps) if len(self.final_gaps) >= 2 else 0.0

    @property
    def lyapunov_nonincreasing(self) -> bool:
        return all(r.lyapunov_nonincreasing for r in self.robots)

    @property
    def passed(self) -> bool:
        return all(c["pass"] for c in self.claims.values())

    def to_dict(self) -> dict:
        def num(x):
            return None if x is None or not math.isfinite(x) else float(x)

        return {
            "robots": [
                {
                    "name": r.name,
                    "min_clearance": num(r.min_clearance),
                    "clearances": [num(c) for c in r.clearances],
                    "final_radius_error": num(r.final_radius_error),
                    "convergence_time": num(r.convergence_time),
                    "side_changes": r.side_changes,
                    "finite": r.finite,
                    "nonfinite_at": r.nonfinite_at,
                    "min_separation": num(r.min_separation),
                    "nearest": r.nearest or None,
                    "filter_active": r.filter_active,
                    "filter_infeasible": r.filter_infeasible,
                }
                for r in self.robots
            ],
            "lyapunov_nonincreasing": self.lyapunov_nonincreasing,
            "final_gaps": [num(g) for g in self.final_gaps],
            "gap_spread": num(self.gap_spread),
            "spacing_time": num(self.spacing_time),
            "claims": self.claims,
            "not_claimed": self.not_claimed,
        }

    def format_table(self) -> str:
        many = len(self.robots) >= 2
        wide = min(NAME_WIDTH, max([12] + [len(r.name) for r in self.robots]))
        head = f"{'robot':<{wide}} {'min clearance [m]':>18} {'final radius error [m]':>23} " \
               f"{'converged at [s]':>17} {'side changes':>13}"
        if many:
            head += f" {'min separation [m]':>19}"
        if self.filter_on:
            head += f" {'filter acted':>13} {'infeasible':>11}"
        lines = [head, "-" * len(head)]
        for r in self.robots:
            conv = "never" if r.convergence_time is None else _fmt(r.convergence_time, ".2f")
            clear = "no obstacle" if not r.clearances else _fmt(r.min_clearance, ".4f")
            sides = "non-finite" if r.nonfinite_at is not None and r.clearances else f"{r.side_changes:d}"
            line = f"{_name(r.name, wide):<{wide}} {clear:>18} {_fmt(r.final_radius_error, '.3e'):>23} {conv:>17} {sides:>13}"
            if many:
                line += f" {_fmt(r.min_separation, '.4f'):>19}"
            if self.filter_on:
                line += f" {r.filter_active:>13d} {r.filter_infeasible:>11d}"
            lines.append(line)
        bad = [r for r in self.robots if r.nonfinite_at is not None]
        if bad:
            lines.append("non-finite trajectory: " + listed([f"{r.name} from t = {_fmt(r.nonfinite_at, '.2f')} s"
                                                             for r in bad]))
        if many and self.final_gaps:
            when = "never" if self.spacing_time is None else f"{_fmt(self.spacing_time, '.2f')} s"
            lines.append("")
            lines.append(f"final angular gaps: {_fmt(min(self.final_gaps), '.2f')} to "
                         f"{_fmt(max(self.final_gaps), '.2f')} deg (spread {_fmt(self.gap_spread, '.2f')} deg; "
                         f"even: {360.0 / len(self.robots):.2f} deg), within {self.spacing_tolerance:g} deg of "
                         f"even from: {when}")
        lines.append("")
        for c in self.claims.values():
            lines.append(f"{'PASS' if c['pass'] else 'FAIL'}  {c['text']}")
        for text in self.not_claimed.values():
            lines.append(f"--    {text}")
        return "\n".join(lines)


def _side_changes(q: np.ndarray, target: np.ndarray, centers: np.ndarray,
                  continuous: np.ndarray | None = None) -> np.ndarray:
    """Sign changes over time of the side of each line C-O_j, summed over j; ``(n,)``.
    A sample on the line (sign 0) keeps the side before it.  ``continuous (T - 1,)``:
    whether sample ``k + 1`` follows sample ``k`` in one piece of the run (default all);
    a change across a discontinuity is not counted."""
    T, n = q.shape[:2]
    total = np.zeros(n, dtype=int)
    dq = q - target  # (T, n, 2)
    k = np.arange(T)[:, None]
    for o in centers:
        to_o = o - target
        side = np.sign(to_o[0] * dq[..., 1] - to_o[1] * dq[..., 0])  # (T, n)
        last = np.maximum.accumulate(np.where(side != 0, k, -1), axis=0)  # the last sample off the line
        held = np.where(last >= 0, np.take_along_axis(side, np.maximum(last, 0), axis=0), 0)
        change = (held[1:] != held[:-1]) & (held[:-1] != 0)
        if continuous is not None:
            change &= continuous[:, None]
        total += np.count_nonzero(change, axis=0)
    return total


def _distance(q: np.ndarray, point: np.ndarray) -> np.ndarray:
    """``|q - point|`` over the last axis, without overflow short of the float range."""
    dq = 0.25 * q - 0.25 * point
    return 4.0 * np.hypot(dq[..., 0], dq[..., 1])


#: Offsets below which :func:`_nearest` scans windows together rather than point by point.
_WIDE = 64


def _bands(p: np.ndarray, a: int) -> tuple[np.ndarray, np.ndarray]:
    """Points ``p (n, 2)`` cut into bands of about sqrt(n) points across axis ``a`` (by
    rank: a cluster gets bands of its own), each ordered along the other axis:
    ``(order, band of each point)``."""
    n = len(p)
    rank = np.empty(n, dtype=int)
    rank[np.lexsort((p[:, 1 - a], p[:, a]))] = np.arange(n)
    band = rank // max(1, math.isqrt(n))
    return np.lexsort((p[:, a], p[:, 1 - a], band)), band


def _nearest(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each point's nearest other point among finite points ``p (n, 2)``: ``(distance
    (n,), index (n,))``, the smallest index among equally near ones, exactly what the
    ``hypot`` of every pair gives.

    The points are cut into bands of y, each sorted by x (:func:`_bands`).  A first guess
    of each point's nearest comes from its 4 neighbours on each side in that order and in
    the same order with x and y swapped; then each point measures every point of the
    bands its guess reaches whose x is within the guess of its own: the nearest is among
    them.  About O(n log n) for points spread over the plane or along curves, up to
    O(n^1.5) for points on one straight line."""
    n = len(p)
    best = np.full(n, np.inf)
    who = np.full(n, n)  # above every index: the first one offered at an infinite distance wins

    def offer(i: np.ndarray, j: np.ndarray) -> None:  # each i once: takes j where nearer, or as near and lower
        r = np.hypot(p[i, 0] - p[j, 0], p[i, 1] - p[j, 1])
        take = (r < best[i]) | ((r == best[i]) & (j < who[i]))
        best[i[take]], who[i[take]] = r[take], j[take]

    for a in (0, 1):
        o = _bands(p, a)[0]
        for k in range(1, min(4, n - 1) + 1):
            offer(o[:-k], o[k:])
            offer(o[k:], o[:-k])
    o, band = _bands(p, 1)
    bands = int(band.max()) + 1
    y_lo = np.full(bands, np.inf)
    y_hi = np.full(bands, -np.inf)
    np.minimum.at(y_lo, band, p[:, 1])
    np.maximum.at(y_hi, band, p[:, 1])
    x0, span = p[:, 0].min(), p[:, 0].max() - p[:, 0].min()
    length = span + 1.0  # each band's keys: band * length + (x - x0), apart from the next band's
    keys = (band * length + (p[:, 0] - x0))[o]
    pad = 4.0 * np.spacing(bands * length)  # rounding of the keys never leaves a point out
    reach = best * (1.0 + 1e-9)  # a point exactly at the guess's distance is inside
    with np.errstate(invalid="ignore", over="ignore"):
        first = np.searchsorted(y_hi, p[:, 1] - reach, "left")  # the bands the guess reaches
        last = np.searchsorted(y_lo, p[:, 1] + reach, "right") - 1
    left = np.clip(p[:, 0] - x0 - reach, 0.0, span)
    right = np.clip(p[:, 0] - x0 + reach, 0.0, span)
    for d in range(int((first - band).min()), int((last - band).max()) + 1):
        near = np.nonzero((band + d >= first) & (band + d <= last))[0]
        base = (band[near] + d) * length
        lo = np.searchsorted(keys, base + left[near] - pad, "left")
        count = np.searchsorted(keys, base + right[near] + pad, "right") - lo
        by = np.argsort(-count, kind="stable")  # the points still scanning at offset k are a prefix
        near, lo, count = near[by], lo[by], count[by]
        # the first points (longest windows) one call each, while their count exceeds the calls
        # that the rest's offsets take: Python's loops stay within twice the least of both
        wide = int(np.count_nonzero(count > np.arange(len(count)) + _WIDE))
        for i, start, c in zip(near[:wide], lo[:wide], count[:wide]):
            j = o[start:start + c]
            j = j[j != i]
            r = np.hypot(p[i, 0] - p[j, 0], p[i, 1] - p[j, 1])
            offer(np.array([i]), j[np.lexsort((j, r))[:1]])
        near, lo, count = near[wide:], lo[wide:], count[wide:]
        for k in range(int(count.max(initial=0))):
            m = int(np.searchsorted(-count, -k, "left"))
            j = o[lo[:m] + k]
            other = j != near[:m]
            offer(near[:m][other], j[other])
    return best, who


#: Up to this many robots, :func:`separations` measures every pair (vectorised over samples,
#: ``PAIRS_BLOCK`` distances a call); beyond, each sample is a sweep (:func:`_nearest`).
PAIRS_MAX = 64
PAIRS_BLOCK = 1 << 21


def separations(q: np.ndarray, progress: Callable[[int, int], None] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(min distance to any other robot (T, n), index of that robot (T, n))`` for control
    points ``q (T, n, 2)`` (m); ``inf`` and -1 with one robot, NaN and -1 for every robot
    at a sample where a control point is not finite.  Up to :data:`PAIRS_MAX` robots every
    pair, many samples at once; beyond, each sample is a sweep (:func:`_nearest`), not
    every pair: 10 000 robots take milliseconds a sample.  Both give the same numbers.
    ``progress(done, total)`` is called as samples are done."""
    T, n = q.shape[:2]
    dist = np.full((T, n), np.inf)
    who = np.full((T, n), -1, dtype=int)
    if n < 2:
        return dist, who
    finite = np.isfinite(q).all(axis=(1, 2))
    dist[~finite] = np.nan
    if n <= PAIRS_MAX:  # few robots: every pair at once, many samples a numpy call (the same numbers)
        rows = np.nonzero(finite)[0]
        step = max(1, PAIRS_BLOCK // (n * n))
        for k in range(0, len(rows), step):
            t = rows[k:k + step]
            d = q[t][:, :, None, :] - q[t][:, None, :, :]
            r = np.hypot(d[..., 0], d[..., 1])
            r[:, np.arange(n), np.arange(n)] = np.inf
            who[t] = np.argmin(r, axis=2)  # the first, i.e. the lowest index, among equally near ones
            dist[t] = np.take_along_axis(r, who[t][..., None], axis=2)[..., 0]
            if progress is not None:
                progress(min(k + step, len(rows)), len(rows))
        return dist, who
    every = max(1, T // 100)
    for t in range(T):
        if finite[t]:
            dist[t], who[t] = _nearest(q[t])
        if progress is not None and (t % every == 0 or t == T - 1):
            progress(t + 1, T)
    return dist, who


def angular_gaps(q: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Each robot's gap to the next one counter-clockwise around C, ``(T, n)`` rad."""
    dq = q - targets[:, None, :]
    sigma = np.arctan2(dq[..., 1], dq[..., 0])
    return np.array([ring_gaps(s)[0] for s in sigma]).reshape(q.shape[:2])


def hold_allowance(times: np.ndarray, poses: np.ndarray, d: float, targets: np.ndarray,
                   target_speed: np.ndarray | None = None) -> np.ndarray:
    """How much ``|e_i|`` may grow between two samples from the zero-order hold alone
    (m^2), ``(T - 1, n)``: Theorem 1 is about the law in continuous time, and a command
    held over a period ``h`` moves the control point along an arc, not along the
    commanded velocity.  With ``e(h) = e(0) + e_dot(0) h + (1/2) e_ddot h^2`` and the law
    making ``sign(e) e_dot(0) <= 0``, ``|e|`` grows by at most ``(1/2) max|e_ddot| h^2``,
    ``e_ddot = 2 |r_dot|^2 + 2 r . q_ddot`` (``r = q - C``), bounded by the arc of each
    period: speed ``s = chord / sinc(phi / 2) / h``, turn ``phi`` (the heading's), so
    ``|q_ddot| = s |phi| / h``.  A term that pushed ``|e|`` up would show at first order
    in ``h``, far above this second-order allowance."""
    from .unicycle import wrap_angle

    times = np.asarray(times, dtype=float)
    q = control_point(poses, d)
    if len(times) < 2:
        return np.zeros((0, q.shape[1]))
    h = np.diff(times)[:, None]
    phi = np.abs(wrap_angle(np.diff(poses[..., 2], axis=0)))
    step = np.diff(q, axis=0)
    chord = np.hypot(step[..., 0], step[..., 1])
    half = 0.5 * phi
    with np.errstate(divide="ignore", invalid="ignore"):
        arc = np.where(half > 1e-9, chord * half / np.sin(half), chord)
        s = np.where(h > 0, arc / h, 0.0)
    cs = 0.0 if target_speed is None else np.maximum(target_speed[:-1], target_speed[1:])[:, None]
    r0 = np.hypot(*(q[:-1] - targets[:-1, None, :]).transpose(2, 0, 1))
    rel = s + cs
    return (rel * h) ** 2 + (r0 + rel * h) * s * phi * h


def _lyapunov(rho: np.ndarray, l: float, checked: np.ndarray | None = None,
              allowance: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per robot: ``|e| = |rho^2 - l^2|`` never grew by more than ``LYAPUNOV_TOLERANCE``
    times the largest ``|e|`` (at least 1 m^2) plus ``allowance (T-1, n)`` (m^2, the
    zero-order hold's, see :func:`hold_allowance`), over the intervals ``checked (T-1, n)``
    (all by default), and whether every ``|e|`` could be compared.

    ``|e|`` is compared divided by that scale; past the float range (``rho`` > 1e154 m)
    the quotient is formed from logarithms, so a finite trajectory always gets a verdict
    (the allowance, negligible there, is then left out)."""
    e_abs = np.abs(rho - l) * (rho + l)
    if np.isfinite(e_abs).all():
        scale = max(1.0, float(e_abs.max(initial=0.0)))
        scaled = e_abs / scale
        if allowance is not None:
            allowance = allowance / scale
    else:
        allowance = None
        with np.errstate(divide="ignore", invalid="ignore"):
            log_e = np.log(np.abs(rho - l)) + np.where(rho > 0, np.log(rho) + np.log1p(l / rho), np.log(l))
        finite_log = log_e[np.isfinite(log_e) | (log_e == -np.inf)]
        log_scale = max(0.0, float(finite_log.max(initial=0.0)))
        scaled = np.exp(log_e - log_scale)
    comparable = np.isfinite(scaled).all(axis=0)
    growth = np.diff(scaled, axis=0)
    if allowance is not None:
        growth = growth - allowance
    bad = growth > LYAPUNOV_TOLERANCE
    if checked is not None:
        bad &= checked
    return ~bad.any(axis=0) & comparable, comparable


def score(times: np.ndarray, q: np.ndarray, names, law: LawParams,
          min_clearance: float = 0.0, radius_tolerance: float = 1e-3, targets: np.ndarray | None = None,
          min_separation: float = 0.0, spacing_tolerance: float = 1.0,
          filter_status: np.ndarray | None = None, hold: np.ndarray | None = None,
          unseen: Mapping[str, str] | None = None, cut: str = "", continuous: np.ndarray | None = None,
          progress: Callable[[int, int], None] | None = None) -> Report:
    """Score a run: ``times (T,)`` s, control points ``q (T, n, 2)`` m.

    ``min_clearance`` is the claimed bound (m) for the obstacle claim; ``radius_tolerance``
    (m) defines convergence; ``targets (T, 2)`` is the target C at each sample (default:
    ``law.target`` throughout); ``min_separation`` (m) the bound of the separation claim
    (0: not claimed); ``spacing_tolerance`` (deg) that of the spacing claim (made when
    ``law.spacing`` is on); ``filter_status (T - 1, n)`` the safety filter's status at the
    control step from each sample to the next (see :func:`filter_status_of`; a last row
    is ignored); ``hold (T - 1, n)`` the growth of ``|e_i|`` the zero-order hold alone may
    cause (:func:`hold_allowance`; default none: float noise only).  See
    :class:`RobotScore` for each metric.  A claim on a figure that is not finite (a robot
    whose trajectory is not, or an ``|e_i|`` that cannot be compared) fails and names the
    robots and the reason.

    What the samples do not show (a recording's): ``unseen`` maps a robot to what of it
    was not seen (samples refused), and every claim then fails, naming it; ``cut`` says
    why the end of the run is not in the samples, and the claims about the end
    (convergence, spacing) then fail, with it; ``continuous (T - 1,)`` says whether each
    sample follows the one before in one piece of the run: Theorem 1 and Corollary 1 are
    judged within the pieces.  ``progress(done, total)`` follows the separations.
    """
    times = np.asarray(times, dtype=float)
    q = np.asarray(q, dtype=float)
    T, n = q.shape[:2]
    C = np.broadcast_to(law.target if targets is None else np.asarray(targets, dtype=float), (T, 2))
    l = law.circle_radius
    moving = targets is not None and bool(np.any(C != C[0]))
    applies, breaking = theorem_1_applies(law)
    status = None  # one row per control step: the step from sample k to k + 1
    if filter_status is not None:
        status = np.asarray(filter_status)[:max(T - 1, 0)]
    while_inactive = not applies and breaking == ["safety"] and status is not None
    checked = None
    if while_inactive:
        checked = np.zeros((max(T - 1, 0), n), dtype=bool)
        checked[:status.shape[0]] = status == 0
    if continuous is not None:
        checked = np.broadcast_to(continuous[:, None], (max(T - 1, 0), n)) & (True if checked is None else checked)
    with np.errstate(over="ignore", invalid="ignore"):
        finite_q = np.isfinite(q).all(axis=-1)  # (T, n)
        rho = _distance(q, C[:, None, :])  # (T, n)
        radius_err = np.abs(rho - l)
        lyap, comparable = _lyapunov(rho, l, checked, hold)
        if len(law.obstacle_radii):
            clear = np.stack([(_distance(q, o) - r).min(axis=0)
                              for o, r in zip(law.obstacle_centers, law.obstacle_radii)], axis=1)  # (n, m)
            sides = _side_changes(q, C[0], law.obstacle_centers, continuous)
        else:
            clear = np.zeros((q.shape[1], 0))
            sides = np.zeros(q.shape[1], dtype=int)
        sep, who = separations(q, progress)
        sep = np.where(np.isnan(sep), np.inf, sep)
        k_sep = np.argmin(sep, axis=0) if T else np.zeros(n, dtype=int)
    acted = np.zeros(n, dtype=int) if status is None else np.count_nonzero(status == ACTIVE, axis=0)
    braked = np.zeros(n, dtype=int) if status is None else np.count_nonzero(status == INFEASIBLE, axis=0)

    robots = []
    for i, name in enumerate(names):
        outside = np.nonzero(~(radius_err[:, i] < radius_tolerance))[0]  # NaN counts as outside
        if len(outside) == 0:
            conv = float(times[0])
        elif outside[-1] == len(times) - 1:
            conv = None
        else:
            conv = float(times[outside[-1] + 1])
        bad = np.nonzero(~finite_q[:, i])[0]
        nearest = names[who[k_sep[i], i]] if n >= 2 and who[k_sep[i], i] >= 0 else ""
        robots.append(RobotScore(
            name=name, clearances=tuple(float(c) for c in clear[i]),
            final_radius_error=float(radius_err[-1, i]), convergence_time=conv,
            side_changes=int(sides[i]), lyapunov_nonincreasing=bool(lyap[i]),
            nonfinite_at=float(times[bad[0]]) if len(bad) else None, lyapunov_finite=bool(comparable[i]),
            min_separation=float(sep[k_sep[i], i]) if n >= 2 else math.inf, nearest=nearest,
            filter_active=int(acted[i]), filter_infeasible=int(braked[i])))

    even = 360.0 / n if n else 0.0
    final_gaps, spacing_time = (), None
    if n >= 2:
        with np.errstate(invalid="ignore"):
            gaps = np.degrees(angular_gaps(q, C))  # (T, n)
            final_gaps = tuple(float(g) for g in gaps[-1])
            off = np.nonzero(~(np.abs(gaps - even).max(axis=1) < spacing_tolerance))[0]  # NaN counts as off
        if len(off) == 0:
            spacing_time = float(times[0])
        elif off[-1] != T - 1:
            spacing_time = float(times[off[-1] + 1])

    def not_finite(figure) -> list[str]:
        return [r.name for r in robots if r.nonfinite_at is not None or not figure(r)]

    by_name = {r.name: r for r in robots}

    def why(names_bad: list[str], what: str) -> str:
        """The reason a claim fails on figures that are not finite."""
        if not names_bad:
            return ""
        parts = [f"{n} (trajectory not finite from t = {_fmt(by_name[n].nonfinite_at, '.2f')} s)"
                 if by_name[n].nonfinite_at is not None else f"{n} (beyond the float range)" for n in names_bad]
        return f"; {what} is not finite for {', '.join(parts)}"

    has_obs = bool(len(law.obstacle_radii))
    claims, not_claimed = {}, {}
    breaks = 0 if continuous is None else int(np.count_nonzero(~np.asarray(continuous, dtype=bool)))
    pieces = f", within each of the {breaks + 1} continuous parts of the run" if breaks else ""
    if has_obs:
        nf = not_finite(lambda r: all(math.isfinite(c) for c in r.clearances))
        ok = [r for r in robots if r.name not in nf]
        worst = min(ok, key=lambda r: r.min_clearance) if ok else None
        worst_text = f"worst {_fmt(worst.min_clearance, '.4f')} m, {worst.name}" if worst else "no finite clearance"
        claims["obstacle_clearance"] = {
            "pass": bool(not nf and worst.min_clearance > min_clearance),
            "bound": min_clearance, "worst": worst.min_clearance if worst else None,
            "robot": worst.name if worst else None, "nonfinite": nf,
            "text": f"obstacle avoidance: every control point stayed more than {_fmt(min_clearance, '.3f')} m "
                    f"from every obstacle circle ({worst_text})" + why(nf, "the clearance"),
        }
    nf = not_finite(lambda r: math.isfinite(r.final_radius_error))
    ok = [r for r in robots if r.name not in nf]
    worst = max(ok, key=lambda r: r.final_radius_error) if ok else None
    worst_text = f"worst {_fmt(worst.final_radius_error, '.2e')} m, {worst.name}" if worst else "no finite radius error"
    claims["convergence"] = {
        "pass": bool(not nf and all(r.convergence_time is not None for r in robots)),
        "tolerance": radius_tolerance, "worst": worst.final_radius_error if worst else None,
        "robot": worst.name if worst else None, "nonfinite": nf,
        "text": f"convergence: every robot ends within {radius_tolerance:g} m of the circle "
                f"of radius {l:g} m{' around the moving target' if moving else ''} ({worst_text})"
                + why(nf, "the radius error"),
    }
    if applies or while_inactive:
        scope = ""
        if hold is not None:
            scope += " beyond the zero-order hold's second-order term"
        scope += pieces
        if while_inactive:
            total = int(acted.sum() + braked.sum())
            scope += (f", while its safety filter is inactive (the filter acted on {total} of "
                      f"{status.size} robot-steps; the law is not tangential there)")
        nf = not_finite(lambda r: r.lyapunov_finite)
        bad = [r.name for r in robots if not r.lyapunov_nonincreasing and r.name not in nf]
        claims["lyapunov"] = {
            "pass": not bad and not nf, "robots_failing": bad + nf, "nonfinite": nf,
            "text": "Theorem 1: every |e_i| = | |q_i - C|^2 - l^2 | never increased" + scope
                    + (f" (increased for {', '.join(bad)})" if bad else "") + why(nf, "|e_i|"),
        }
    else:
        reasons = {"safety": "the safety filter is on and its status is unknown",
                   "target": "the target moves and its velocity is not fed forward"}
        not_claimed["lyapunov"] = "Theorem 1 not claimed: " + "; ".join(reasons.get(b, b) for b in breaking)
    if has_obs:
        reasons = []
        if law.spacing.active:
            reasons.append("the spacing term (k_s > 0) moves robots around C by design")
        if law.safety.active:
            reasons.append("the safety filter may push robots across")
        if moving or law.motion.moving:
            reasons.append("the target moves, and the line through C and O with it")
        if reasons:
            not_claimed["side_of_line"] = "Corollary 1 not claimed: " + "; ".join(reasons)
        else:
            nf = not_finite(lambda r: True)
            bad = [r.name for r in robots if r.side_changes and r.name not in nf]
            claims["side_of_line"] = {
                "pass": not bad and not nf, "robots_failing": bad + nf, "nonfinite": nf,
                "text": "Corollary 1: every robot stayed on its side of the line through C and O" + pieces
                        + (f" (crossed: {', '.join(bad)})" if bad else "") + why(nf, "the side of the line"),
            }
    if min_separation > 0 and n >= 2:
        nf = not_finite(lambda r: math.isfinite(r.min_separation))
        ok = [r for r in robots if r.name not in nf]
        worst = min(ok, key=lambda r: r.min_separation) if ok else None
        worst_text = (f"closest {_fmt(worst.min_separation, '.4f')} m, {worst.name} and {worst.nearest}" if worst
                      else "no finite separation")
        claims["min_separation"] = {
            "pass": bool(not nf and worst.min_separation >= min_separation),
            "bound": min_separation, "worst": worst.min_separation if worst else None,
            "robots": [worst.name, worst.nearest] if worst else [], "nonfinite": nf,
            "text": f"separation: every pair of control points stayed at least {_fmt(min_separation, '.3f')} m apart "
                    f"({worst_text})" + why(nf, "the separation"),
        }
    if law.spacing.active and n >= 2:
        nf = [r.name for r in robots if r.nonfinite_at is not None]
        dev = max(abs(g - even) for g in final_gaps)
        finite = all(math.isfinite(g) for g in final_gaps)
        claims["spacing"] = {
            "pass": bool(not nf and finite and dev <= spacing_tolerance),
            "tolerance": spacing_tolerance, "worst": dev if finite else None,
            "gaps": [g if math.isfinite(g) else None for g in final_gaps], "nonfinite": nf,
            "text": f"spacing: every final angular gap within {spacing_tolerance:g} deg of {even:.2f} deg "
                    f"(gaps {_fmt(min(final_gaps), '.2f')} to {_fmt(max(final_gaps), '.2f')} deg)" + why(nf, "the angular gaps"),
        }
    _not_seen(claims, unseen or {}, cut)
    return Report(robots=tuple(robots), claims=claims, not_claimed=not_claimed, final_gaps=final_gaps,
                  spacing_time=spacing_time, spacing_tolerance=spacing_tolerance, filter_on=law.safety.active)


#: The claims about how the run ends, which a recording cut before its end cannot judge.
END_CLAIMS = ("convergence", "spacing")


def _not_seen(claims: dict, unseen: Mapping[str, str], cut: str) -> None:
    """Fail the claims that samples not seen could break (see :func:`score`), saying why."""
    for name, claim in claims.items():
        reasons = []
        if unseen:
            reasons.append("not every sample was seen: " + listed([f"{r}: {why}" for r, why in unseen.items()]))
            claim["unseen"] = list(unseen)
        if cut and name in END_CLAIMS:
            reasons.append(cut)
            claim["cut"] = cut
        if reasons:
            claim["pass"] = False
            claim["text"] += "".join(f"; {r}" for r in reasons)


def filter_status_of(times: np.ndarray, poses: np.ndarray, law: LawParams, control_rate: float | None = None,
                     q0: np.ndarray | None = None) -> np.ndarray:
    """The safety filter's status ``(T, n)`` at each sample of ``poses (T, n, 3)``: the law
    computed again on those poses, every robot seeing every other, the target where its
    path is at ``times`` (snapped to the control instants ``k / control_rate`` when the
    samples are those, as in lock-step and headless).  Exact for lock-step runs (the
    agents computed on exactly these poses); an estimate in real time."""
    from .simulation import step_time

    poses = np.asarray(poses, dtype=float)
    T, n = poses.shape[:2]
    out = np.zeros((T, n), dtype=np.int8)
    if not law.safety.active or T == 0:
        return out
    q0 = control_point(poses[0], law.control_point_offset) if q0 is None else q0
    sign = side_sign(q0, law.target, law.obstacle_centers)
    t = np.asarray(times, dtype=float)
    if control_rate:
        k = np.round(t * control_rate)
        if np.all(np.abs(t * control_rate - k) < 1e-6):
            t = np.array([step_time(int(x), control_rate) for x in k])
    for s in range(T):
        if law.motion.moving:
            C, C_dot = law.target_state(t[s])
            out[s] = control_status(poses[s], sign, law, C, C_dot)[2]
        else:
            out[s] = control_status(poses[s], sign, law)[2]
    return out


def score_poses(times: np.ndarray, poses: np.ndarray, names, scenario, unseen: Mapping[str, str] | None = None,
                cut: str = "", continuous: np.ndarray | None = None,
                progress: Callable[[int, int], None] | None = None) -> Report:
    """Score robot poses ``(T, n, 3)`` of a :class:`~formation_ros.core.scenario.Scenario`: the
    control points are computed with its offset ``d``, the bounds are its claims.  With a
    term beyond the paper on, Theorem 1 allows the zero-order hold's second-order term
    (:func:`hold_allowance`) and the safety filter's status is the law computed again on
    the poses (:func:`filter_status_of`); the paper's law alone is scored as it always was.

    Runs are scored at the odometry instants (once per control period in lock-step and
    headless, at ``odom_rate`` in real time), which is also what a recording holds, so a
    live run and its recording give the same numbers.  ``unseen``, ``cut``, ``continuous``
    and ``progress``: as for :func:`score`."""
    poses = np.asarray(poses, dtype=float)
    law = scenario.law
    q = control_point(poses, law.control_point_offset)
    times = np.asarray(times, dtype=float)
    targets, speed = None, None
    if law.motion.moving:
        targets, C_dot = law.target_state(times)
        speed = np.hypot(C_dot[:, 0], C_dot[:, 1])
    hold = None  # the paper's law alone: |e_i| checked to float noise, as always
    if law.spacing.active or law.safety.active or law.motion.moving:
        # terms that keep robots moving along the circle: the zero-order hold's share allowed
        with np.errstate(over="ignore", invalid="ignore"):
            hold = hold_allowance(times, poses, law.control_point_offset,
                                  targets if targets is not None else np.broadcast_to(law.target, (len(times), 2)),
                                  speed)
    status = None
    if law.safety.active:
        q0 = control_point(scenario.initial_poses, law.control_point_offset)
        status = filter_status_of(times, poses, law, scenario.control_rate, q0)
    return score(times, q, names, law, scenario.min_clearance, scenario.radius_tolerance, targets=targets,
                 min_separation=scenario.shared["claims.min_separation"],
                 spacing_tolerance=scenario.shared["claims.spacing_tolerance"], filter_status=status, hold=hold,
                 unseen=unseen, cut=cut, continuous=continuous, progress=progress)
