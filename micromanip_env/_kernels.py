"""numba kernels of the contact model (private).

Wrench triangles, the exact support-function ε-metric, wrench-set membership and the parallel
stability-table kernels. Public code validates its input and calls these; each kernel has a
plain numpy/scipy reference twin in the tests.

A wrench triangle is a ``(3, 3)`` array of its vertices ``[v_po, v_+, v_-]`` in wrench space
``(f_x, f_y, m_z/ρ)``. A grasp is given by indices into an ``(l, 3, 3)`` array of triangles.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

#: One policy for every kernel: cached on disk, IEEE semantics (no fastmath, so the kernels
#: agree with their reference twins to rounding).
JIT = {"cache": True, "fastmath": False, "nogil": True}
njit = numba.njit(**JIT)
njit_parallel = numba.njit(parallel=True, **JIT)

_REL_TOL = 1e-9


# -- calls that skip the dispatcher's typing ---------------------------------------------------
#
# numba's dispatcher types every argument on every call. For plain arrays and scalars that runs
# in C, but a record (a namedtuple of arrays) or a typed container is typed in Python, field by
# field: 0.3 ms a call for the search's records, more than a short search itself takes. A
# compiled overload's entry point takes the arguments as they are and checks nothing, so it may
# only see arguments of the very types it was compiled for. :func:`call_compiled` keys the entry
# point by a layout of the arguments that fixes their numba types (each array's dtype, rank,
# contiguity, alignment and write flag; each record's class and fields; each typed container's
# type; each scalar's class) and goes through the dispatcher wherever that layout is new.

_ENTRIES: dict = {}
#: Per kernel and argument position, the last few records of many fields passed there, by
#: ``id``, each with its layout (the graph's and the detour models come back with every query,
#: the resting and held detour models by turns): a record is kept alive while it is here, so
#: that its ``id`` is not reused. A record's arrays must keep their flags (a record is built
#: once and not changed).
_LAST: dict = {}
_MANY_FIELDS = 8
_KEPT_PER_POSITION = 4
_SCALARS = (bool, int, float, complex, np.bool_, np.integer, np.floating, np.complexfloating, type(None))


def _layout(value):
    """What fixes ``value``'s numba type, cheaply (:func:`call_compiled`): an array's dtype (its
    byte order and fields included), rank, contiguity, alignment and write flag; a tuple's class
    and fields; a typed container's type; a scalar's class; numba's own type of anything else."""
    kind = type(value)
    if kind is float or kind is bool:  # the common scalars first, by their exact class
        return kind
    if kind is int and -2**63 <= value < 2**63:
        return kind
    if isinstance(value, np.ndarray):
        f = value.flags
        return value.dtype, value.ndim, f.c_contiguous, f.f_contiguous, f.aligned, f.writeable
    if isinstance(value, tuple):
        return (type(value), *map(_layout, value))
    kind = getattr(value, "_numba_type_", None)  # typed Dict and List
    if kind is not None:
        return kind
    if isinstance(value, _SCALARS) and not (isinstance(value, int) and abs(value) >= 2**63):
        return type(value)
    return numba.typeof(value)  # a list, a set, an int past int64: what the dispatcher types it as


def _argument_layout(kernel, position: int, value):
    if not (isinstance(value, tuple) and len(value) >= _MANY_FIELDS):
        return _layout(value)
    kept = _LAST.setdefault((kernel, position), {})
    known = kept.get(id(value))
    if known is not None and known[0] is value:
        return known[1]
    layout = _layout(value)
    while len(kept) >= _KEPT_PER_POSITION:
        kept.pop(next(iter(kept)))
    kept[id(value)] = (value, layout)
    return layout


def bind(kernel: Any, *args: Any) -> Callable[..., Any]:
    """``kernel``'s machine code for the types of ``args`` (compiled, or loaded from numba's
    cache, now), to be called with arguments of exactly those types and no type dispatch per
    call. Under ``NUMBA_DISABLE_JIT``, ``kernel`` itself."""
    compile_for = getattr(kernel, "compile", None)
    if compile_for is None:
        return kernel
    return compile_for(tuple(numba.typeof(a) for a in args))


def call_compiled(kernel: Any, *args: Any) -> Any:
    """``kernel(*args)`` through the machine code for these arguments' types (:func:`bind`),
    bound once per layout of the arguments."""
    key = (kernel, tuple(_argument_layout(kernel, i, a) for i, a in enumerate(args)))
    entry = _ENTRIES.get(key)
    if entry is None:
        entry = _ENTRIES[key] = bind(kernel, *args)
    return entry(*args)


@njit
def wrench_triangles(points, normals, mu, f_po, f_max, rho):
    """``(k, 3, 3)`` wrench triangles ``[v_po, v_+, v_-]`` of contacts at ``points`` (µm) with
    outward unit ``normals``, friction ``mu``, pull-off ``f_po`` and push ``f_max`` (µN)."""
    k = points.shape[0]
    out = np.empty((k, 3, 3))
    side = mu * (f_max + f_po)
    for i in range(k):
        nx, ny = normals[i, 0], normals[i, 1]
        tx, ty = -ny, nx
        px, py = points[i, 0], points[i, 1]
        fx = np.empty(3)
        fy = np.empty(3)
        fx[0], fy[0] = f_po * nx, f_po * ny
        fx[1], fy[1] = -f_max * nx + side * tx, -f_max * ny + side * ty
        fx[2], fy[2] = -f_max * nx - side * tx, -f_max * ny - side * ty
        for v in range(3):
            out[i, v, 0] = fx[v]
            out[i, v, 1] = fy[v]
            out[i, v, 2] = (px * fy[v] - py * fx[v]) / rho
    return out


@njit
def _support(tri, ids, k, u0, u1, u2):
    """Support function ``h(u) = Σ_i max_v ⟨u, w_{i,v}⟩`` of the grasp's wrench set."""
    h = 0.0
    for a in range(k):
        i = ids[a]
        m = u0 * tri[i, 0, 0] + u1 * tri[i, 0, 1] + u2 * tri[i, 0, 2]
        d = u0 * tri[i, 1, 0] + u1 * tri[i, 1, 1] + u2 * tri[i, 1, 2]
        if d > m:
            m = d
        d = u0 * tri[i, 2, 0] + u1 * tri[i, 2, 1] + u2 * tri[i, 2, 2]
        if d > m:
            m = d
        h += m
    return h


@njit
def _scale(tri, ids, k):
    s = 0.0
    for a in range(k):
        for v in range(3):
            for c in range(3):
                x = abs(tri[ids[a], v, c])
                if x > s:
                    s = x
    return s


@njit
def _degenerate_distance(tri, ids, k, x):
    """Distance from ``x`` to a wrench set of dimension ≤ 1 (a segment or a point)."""
    n = 3**k
    pts = np.zeros((n, 3))
    for m in range(n):
        code = m
        for a in range(k):
            v = code % 3
            code //= 3
            for c in range(3):
                pts[m, c] += tri[ids[a], v, c]
    best = -1.0
    p_lo = 0
    p_hi = 0
    for i in range(n):
        for j in range(i + 1, n):
            d = 0.0
            for c in range(3):
                d += (pts[i, c] - pts[j, c]) ** 2
            if d > best:
                best, p_lo, p_hi = d, i, j
    seg = pts[p_hi] - pts[p_lo]
    rel = x - pts[p_lo]
    length2 = seg[0] ** 2 + seg[1] ** 2 + seg[2] ** 2
    t = 0.0
    if length2 > 0.0:
        t = min(1.0, max(0.0, (rel[0] * seg[0] + rel[1] * seg[1] + rel[2] * seg[2]) / length2))
    r0 = rel[0] - t * seg[0]
    r1 = rel[1] - t * seg[1]
    r2 = rel[2] - t * seg[2]
    return math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)


@njit
def _edge(t, e):
    """Edge ``e`` of triangle ``t``, the vector from vertex ``e`` to vertex ``e + 1`` (mod 3),
    and the index of the third vertex."""
    j = (e + 1) % 3
    return t[j, 0] - t[e, 0], t[j, 1] - t[e, 1], t[j, 2] - t[e, 2], (e + 2) % 3


@njit
def _directions_test(tri, ids, k, x, facets_only):
    """Loop over the candidate directions ``U``.

    With ``facets_only`` returns ``min_u h(u) − ⟨u, x⟩`` over the facet normals of the wrench
    set (the signed distance of ``x`` to the boundary for a full-dimensional set); otherwise the
    same minimum over every candidate direction (its sign is the membership test). Returns
    ``nan`` when the set has no facet direction (dimension ≤ 1).
    """
    scale = _scale(tri, ids, k)
    tol = _REL_TOL * max(scale, 1e-300)
    best = np.inf
    found = False
    x0, x1, x2 = x[0], x[1], x[2]
    # 1. normals of each contact's triangle plane: always facet normals of the sum
    for a in range(k):
        t = tri[ids[a]]
        e10, e11, e12, _ = _edge(t, 0)
        f0, f1, f2 = t[2, 0] - t[0, 0], t[2, 1] - t[0, 1], t[2, 2] - t[0, 2]
        c0 = e11 * f2 - e12 * f1
        c1 = e12 * f0 - e10 * f2
        c2 = e10 * f1 - e11 * f0
        nrm = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        l1 = math.sqrt(e10 * e10 + e11 * e11 + e12 * e12)
        l2 = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
        if nrm <= 1e-12 * l1 * l2 or nrm == 0.0:
            continue
        u0, u1, u2 = c0 / nrm, c1 / nrm, c2 / nrm
        for sign in (1.0, -1.0):
            v0, v1, v2 = sign * u0, sign * u1, sign * u2
            val = _support(tri, ids, k, v0, v1, v2) - (v0 * x0 + v1 * x1 + v2 * x2)
            found = True
            if val < best:
                best = val
    # 2. cross products of an edge of one triangle with an edge of another
    for a in range(k):
        ta = tri[ids[a]]
        for b in range(a + 1, k):
            tb = tri[ids[b]]
            for ea in range(3):
                d0, d1, d2, ka = _edge(ta, ea)
                la = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
                if la <= tol:
                    continue
                for eb in range(3):
                    g0, g1, g2, kb = _edge(tb, eb)
                    lb = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
                    if lb <= tol:
                        continue
                    c0 = d1 * g2 - d2 * g1
                    c1 = d2 * g0 - d0 * g2
                    c2 = d0 * g1 - d1 * g0
                    nrm = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
                    if nrm <= 1e-12 * la * lb:
                        continue
                    u0, u1, u2 = c0 / nrm, c1 / nrm, c2 / nrm
                    # the third vertex relative to the edge's first, for the facet test
                    pa = (ta[ka, 0] - ta[ea, 0]) * u0 + (ta[ka, 1] - ta[ea, 1]) * u1 + (ta[ka, 2] - ta[ea, 2]) * u2
                    pb = (tb[kb, 0] - tb[eb, 0]) * u0 + (tb[kb, 1] - tb[eb, 1]) * u1 + (tb[kb, 2] - tb[eb, 2]) * u2
                    for sign in (1.0, -1.0):
                        # a facet normal iff both edges are the faces of their triangles in
                        # direction u: the third vertices lie on the far side
                        if facets_only and (sign * pa > tol or sign * pb > tol):
                            continue
                        v0, v1, v2 = sign * u0, sign * u1, sign * u2
                        val = _support(tri, ids, k, v0, v1, v2) - (v0 * x0 + v1 * x1 + v2 * x2)
                        found = True
                        if val < best:
                            best = val
    if not found:
        return np.nan
    return best


@njit
def quality_ids(tri, ids, k):
    """ε-quality of the grasp made of triangles ``tri[ids[:k]]``: ``min_{u ∈ U} h(u)`` over the
    facet normals of its wrench set. Flat sets give ``−|distance to their plane|``; sets of
    dimension ≤ 1 give ``−distance`` to the segment. Fewer than two contacts give ``−inf``."""
    if k < 2:
        return -np.inf
    zero = np.zeros(3)
    q = _directions_test(tri, ids, k, zero, True)
    if np.isnan(q):
        return -_degenerate_distance(tri, ids, k, zero)
    return q


@njit
def contains_ids(tri, ids, k, x):
    """Whether wrench ``x`` lies in the grasp's wrench set (tolerance 1e-9 relative)."""
    margin = _directions_test(tri, ids, k, x, False)
    scale = max(_scale(tri, ids, k), 1e-300)
    if np.isnan(margin):
        return _degenerate_distance(tri, ids, k, x) <= _REL_TOL * scale
    return margin >= -_REL_TOL * scale


@njit
def grasp_quality(tri):
    """ε-quality of the grasp whose contacts have the ``(k, 3, 3)`` triangles ``tri``."""
    k = tri.shape[0]
    ids = np.arange(k)
    return quality_ids(tri, ids, k)


@njit
def contains(tri, x):
    """Whether wrench ``x`` lies in the wrench set of the triangles ``tri``."""
    k = tri.shape[0]
    ids = np.arange(k)
    return contains_ids(tri, ids, k, x)


@njit
def batch_quality(tri, grasps):
    """Quality of many grasps: ``grasps`` is ``(m, k)`` of indices into ``tri``, ``-1`` = free."""
    m = grasps.shape[0]
    out = np.empty(m)
    ids = np.empty(3, np.int64)
    for g in range(m):
        k = 0
        for c in range(grasps.shape[1]):
            if grasps[g, c] >= 0:
                ids[k] = grasps[g, c]
                k += 1
        out[g] = quality_ids(tri, ids, k)
    return out


# -- stability tables ---------------------------------------------------------------------------
@njit
def _separated(centres, i, j, min_sep2):
    dx = centres[i, 0] - centres[j, 0]
    dy = centres[i, 1] - centres[j, 1]
    return dx * dx + dy * dy >= min_sep2


@njit_parallel
def pair_tables(tri, admissible, centres, min_sep, w_hold, q2, stable2):
    """Fill the 2-finger quality and stability tables (symmetric ``(l, l)``)."""
    n = tri.shape[0]
    min_sep2 = min_sep * min_sep
    for i in numba.prange(n):
        ids = np.empty(3, np.int64)
        ids[0] = i
        for j in range(n):
            if j == i or not (admissible[i] and admissible[j]):
                q2[i, j] = np.nan
                stable2[i, j] = False
                continue
            if not _separated(centres, i, j, min_sep2):
                q2[i, j] = np.nan
                stable2[i, j] = False
                continue
            ids[1] = j
            q = quality_ids(tri, ids, 2)
            q2[i, j] = q
            stable2[i, j] = q >= w_hold


@njit_parallel
def triple_tables(tri, admissible, centres, min_sep, w_hold, q3, stable3, rows):
    """Fill the 3-finger tables for the sorted triples whose smallest index is in ``rows``;
    every permutation of a triple gets the same value."""
    n = tri.shape[0]
    min_sep2 = min_sep * min_sep
    for r in numba.prange(rows.shape[0]):
        i = rows[r]
        ids = np.empty(3, np.int64)
        ids[0] = i
        for j in range(i + 1, n):
            for k in range(j + 1, n):
                q = np.nan
                ok = (
                    admissible[i] and admissible[j] and admissible[k]
                    and _separated(centres, i, j, min_sep2)
                    and _separated(centres, i, k, min_sep2)
                    and _separated(centres, j, k, min_sep2)
                )
                if ok:
                    ids[1] = j
                    ids[2] = k
                    q = quality_ids(tri, ids, 3)
                s = ok and q >= w_hold
                q3[i, j, k] = q3[i, k, j] = q3[j, i, k] = q
                q3[j, k, i] = q3[k, i, j] = q3[k, j, i] = q
                stable3[i, j, k] = stable3[i, k, j] = stable3[j, i, k] = s
                stable3[j, k, i] = stable3[k, i, j] = stable3[k, j, i] = s


@njit_parallel
def detach_table(tri, stable2, stable3, pulls, out):
    """``out[a, b, k]``: from the stable triple ``{a, b, k}``, finger ``k`` may detach: the pair
    ``(a, b)`` is stable and resists the detaching pull, i.e. ``pulls[k] = −d_k ∈ W(a, b)``."""
    n = tri.shape[0]
    for a in numba.prange(n):
        ids = np.empty(3, np.int64)
        ids[0] = a
        for b in range(n):
            for k in range(n):
                out[a, b, k] = False
            if b <= a or not stable2[a, b]:
                continue
            ids[1] = b
            for k in range(n):
                if stable3[a, b, k]:
                    out[a, b, k] = contains_ids(tri, ids, 2, pulls[k])
    for a in numba.prange(n):
        for b in range(a):
            for k in range(n):
                out[a, b, k] = out[b, a, k]


@njit_parallel
def pickup_tables(tri, accessible, stable2, stable3, lift_wrench, pick2, pick3):
    """Pick-up tables: stable grasps on accessible samples that resist the substrate pull
    (``lift_wrench = −d_sub ∈ W(G)``)."""
    n = tri.shape[0]
    for i in numba.prange(n):
        ids = np.empty(3, np.int64)
        ids[0] = i
        for j in range(n):
            ok = accessible[i] and accessible[j] and stable2[i, j]
            if ok:
                ids[1] = j
                ok = contains_ids(tri, ids, 2, lift_wrench)
            pick2[i, j] = ok
            for k in range(n):
                ok3 = accessible[i] and accessible[j] and accessible[k] and stable3[i, j, k]
                if ok3:
                    ids[1] = j
                    ids[2] = k
                    ok3 = contains_ids(tri, ids, 3, lift_wrench)
                pick3[i, j, k] = ok3
