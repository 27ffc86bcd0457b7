"""Vectorised NumPy scanline rasterizer and the G-buffer it produces.

Design (``docs/performance.md``): spans per (triangle, row), fragments per
span, both generated with ``np.repeat``/``cumsum`` and no Python loop over
triangles or pixels; z-resolve with one ``np.minimum.at`` into a packed
``uint64`` buffer (float32 depth bits high, face id low); interpolation
weights computed afterwards, for the winning pixels only (deferred shading).

Fill rule: pixel centres (i + 0.5, j + 0.5) are sampled. In raster
coordinates (x right, y down; world-CCW faces appear clockwise) the rule is
top-left: a centre exactly on a horizontal top edge or on a left edge is
inside, one on a bottom or right edge is outside. Rows are taken on the
half-open interval [y_min, y_max) and columns on [x_left, x_right); the column
bounds are fixed with each edge's exact edge function, evaluated from the
edge's upper endpoint, so two triangles that share an edge compute identical
values and neither double-cover nor leave a crack.

The shading contract: a shading pass sees the ``GBuffer`` and nothing else of the
rasterizer. Through it, the pass reads the per-pixel fields, the runs (``Runs``, in
``RunChunk`` s, whose per-run fields are ``RunFields``) and the per-face set-up
(``GBuffer.setup``, a ``FaceSetup``: raster coordinates, corner order, doubled areas,
thin faces), all documented with shapes and dtypes below. The module constants that set
how work is batched (``RUN_CHUNK``, ``RUN_CHUNK_RUNS``) and which faces are thin
(``THIN_FACE``) are read here at call time, and a pass reaches them only through
``GBuffer.pixel_chunk``, ``Runs.chunks`` and ``GBuffer.thin_pixels``; so a test that
changes them changes what the passes do, and no pass keeps a copy.

Threads (docs/performance.md, "Threads over image bands"): with ``threads`` above 1,
``rasterize`` sets the faces up over groups of face batches and then draws one band of rows per
thread, each into its own rows of the z-buffer; the G-buffer builds its runs, chunks, weights
and mask on its ``threads`` the same way; and ``GBuffer.bands`` cuts it into ``GBufferBand`` s,
G-buffers of their own, for a pass to shade one per thread. Every value is computed from its
own face, span, row, run and chunk, the chunks do not depend on the thread count, and the
z-resolve's minimum does not depend on order, so any thread count gives the same G-buffer and
the same images, bit for bit. ``thread_map`` runs the bands; with one thread it starts none.
"""

from __future__ import annotations

import os
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from .kernels import select_int

__all__ = ["GBuffer", "GBufferBand", "Runs", "RunChunk", "RunFields", "FaceSetup", "rasterize", "fragments",
           "RasterStats", "thread_map"]

_EMPTY = np.uint64(0xFFFFFFFFFFFFFFFF)
#: The uint32 halves of a packed z-buffer key: the face id (low) and the depth bits (high).
_LOW, _HIGH = (0, 1) if sys.byteorder == "little" else (1, 0)

#: Triangles set up at once, and fragments generated at once: these bound the
#: rasterizer's temporary memory whatever the mesh size (docs/performance.md:
#: batches of triangles, folded into one packed z-buffer, give the same image). They
#: are small so that the dozens of per-face, per-span and per-fragment temporaries stay
#: in the 2 MB L2: an elementwise op here costs about 0.4 ns per float64 up to 64k
#: elements and 0.8 ns from 128k. Measured against 2^18 faces and 2^21 fragments, the
#: rasterizer took 0.65x the time at 1M triangles and 2048^2, about 0.8x at 1M
#: triangles and 512^2, 0.75x at 360 triangles and 2048^2, and 0.9x at 40k triangles
#: and 512^2 (2^14 faces was a little faster at 1M and 512^2, a little slower elsewhere).
FACE_BATCH = 1 << 13
#: Meshes with at least this many faces per image pixel take ``FINE_FACE_BATCH`` faces per
#: batch: most of their faces cover a pixel centre or none, so few survive the per-face
#: stage, and the span stage's temporaries stay as small as with 2^13 larger faces; the
#: per-batch overhead is then what counts. Against 2^13, measured in one process: 0.89x at
#: 1M triangles and 512^2, 0.91x at 1M and 1024^2, 0.92x at 5M and 2048^2, 0.95x at 250k
#: and 512^2; but 1.03x at 40k and 512^2 and 0.97x at 1M and 2048^2 (0.15 and 0.24 faces
#: per pixel), so coarser meshes keep 2^13.
FINE_FACES_PER_PIXEL = 0.5
FINE_FACE_BATCH = 1 << 14
#: With threads, faces per batch of a band's span stage (``_band_groups``), and how many
#: face batches the per-face stage takes at once (``THREADED_BATCHES``): NumPy calls on 16k
#: elements ran 0.86x as fast on two threads as on one here (handing the GIL over costs about
#: what the call does), on 64k elements 1.6x; the batch sizes of one thread are the cache's.
BAND_FACES = 1 << 16
THREADED_BATCHES = 4
#: Spans per sub-batch of a face batch (whole faces; see ``fragments``).
SPAN_BATCH = 1 << 17
#: Raster coordinates up to this size keep the span-end estimates within ~2^-12 px of the
#: crossings, so one edge function per span end decides it; a frame with a corner further
#: out evaluates two per end, which tolerates estimates up to a pixel off. (On 9 000 random
#: triangles with one corner 2^40 to 2^52 px out, the two ways first disagreed from 2^50 px.)
NEAR_COORDINATE = 2.0 ** 40
#: Mean run length above which per-run values are expanded with ``np.repeat``
#: rather than gathered per pixel (``RunChunk.repeat``).
_LONG_RUNS = 8
#: Mean run length below which every covered pixel is made a run of its own (fine
#: meshes at low resolution, where nearly every run is one pixel anyway): then nothing
#: is expanded along a run, and the passes skip their along-run terms (``RunChunk.unit``).
_UNIT_RUNS = 1.25
#: Covered pixels per ``RunChunk``, and runs per chunk at most: the shading passes'
#: temporaries (dozens of per-run and a few per-pixel float64 arrays) stay in the 2 MB L2
#: and are reused across chunks. Where runs are short the per-run arrays fill it, so the
#: run budget binds (fine meshes at 512^2); where they are long, the pixel budget. In one
#: process against 2^15 pixels alone, this made slerp 0.85x to 0.95x (360 triangles at
#: 2048^2 to 40k at 2048^2) and Phong 0.9x at 1M triangles and 512^2, nothing more than
#: 3% slower.
RUN_CHUNK = 1 << 16
RUN_CHUNK_RUNS = 1 << 13
FRAGMENT_BATCH = 1 << 17

#: A face is *thin* when the sum of its squared edge lengths exceeds this times its doubled
#: area: its barycentric planes then amplify rounding by more than ~1e3 (1 / sin of its
#: smallest angle, or its aspect ratio), so plane weights at its own pixel centres can
#: leave [0, 1] by more than ~1e-13. A world-collinear triangle projects to a doubled area
#: of ~1e-14 px^2 and is drawn; its weights come out as -0.1 or 1.1. The run-based passes
#: send the pixels of thin faces to the per-pixel path, whose weights are clamped and
#: renormalised (``GBuffer.weights_at``): found by fuzzing the fast paths against it.
THIN_FACE = 2e3


#: Bands per thread in the shading passes (``GBuffer.bands``): a few more bands than threads
#: are taken up as threads come free, so a band whose pixels cost more (the hard pixels of a
#: limb, a busy neighbour on the machine) does not leave the other threads idle.
BANDS_PER_THREAD = 2
#: Pixels per band at least (covered pixels in the G-buffer's bands and its runs and weights,
#: image pixels in the reference's; the rasterizer draws in bands with twice this many image
#: pixels per thread, or ``THREADED_BATCHES`` face batches per thread): below this a stage runs
#: in the calling thread alone. A band costs its thread hand-overs of the GIL beside its work;
#: measured on the benchmark spheres, a 512^2 frame of 360 or 40k triangles (168k covered
#: pixels, stages of 1 to 10 ms) took 1.3 times as long on two threads as on one, while at
#: 2048^2, and at 1M triangles, two threads were faster.
MIN_BAND_PIXELS = 1 << 17

# the pools of ``thread_map``, one per worker count, started on first use and kept for the
# process: starting threads for every stage of every frame would cost more than a small frame
_POOLS: dict[int, ThreadPoolExecutor] = {}
_POOLS_LOCK = threading.Lock()
# set in every thread that is running a task of ``thread_map``: a nested call runs serially
_WORKING = threading.local()
if hasattr(os, "register_at_fork"):          # a forked child has none of its parent's threads
    os.register_at_fork(after_in_child=_POOLS.clear)


def _pool(workers: int) -> ThreadPoolExecutor:
    with _POOLS_LOCK:
        pool = _POOLS.get(workers)
        if pool is None:
            pool = _POOLS[workers] = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="meshshade-band")
        return pool


def thread_map(fn, items, threads: int) -> list:
    """``[fn(item) for item in items]``, on up to ``threads`` threads.

    NumPy releases the GIL inside its ufunc loops, takes and reductions, so bands of an image
    processed by NumPy calls use every core. The calling thread takes items too, and the items
    go to whichever thread is free next. With ``threads`` 1, or one item, or when called from
    inside a task of another ``thread_map``, everything runs in the calling thread, in order,
    and no pool is used or started. The results are in the order of ``items`` whatever thread
    ran each; an exception in any task is raised after every task has finished.

    Parameters
    ----------
    fn : callable, item -> result
        Thread-safe: tasks run at the same time (each writes only its own part of any shared
        output).
    items : iterable
    threads : int, at least 1

    Returns
    -------
    list of the results, in the order of ``items``.
    """
    items = list(items)
    workers = min(int(threads), len(items)) - 1
    if workers < 1 or getattr(_WORKING, "active", False):
        return [fn(item) for item in items]
    out: list = [None] * len(items)
    order = iter(range(len(items)))
    taking = threading.Lock()

    def work():
        _WORKING.active = True
        try:
            while True:
                with taking:
                    i = next(order, None)
                if i is None:
                    return
                out[i] = fn(items[i])
        finally:
            _WORKING.active = False

    futures = [_pool(workers).submit(work) for _ in range(workers)]
    errors = []
    try:
        work()
    except BaseException as exc:                # the others finish first: no task outlives the call
        errors.append(exc)
    for f in futures:
        exc = f.exception()
        if exc is not None:
            errors.append(exc)
    if errors:
        raise errors[0]
    return out

@dataclass(frozen=True)
class RasterStats:
    """Counts from one rasterization (for diagnostics and tests)."""

    faces_in: int
    faces_degenerate: int
    faces_culled: int
    spans: int
    fragments: int


@dataclass(frozen=True)
class FaceSetup:
    """Per-face raster set-up, shared by the rasterizer and the shading passes
    (``GBuffer.setup``).

    ``area2`` and ``order`` are filled batch by batch as the rasterizer sets the faces
    up, so no (3, F) coordinate table is kept; a pass reads them after ``rasterize``
    returns, when every face that can win a pixel has them.

    Attributes
    ----------
    X, Y : (V,) float64
        Raster coordinates of the vertices (x right, y down, pixels), contiguous.
    faces_t : (3, F) intp
        Corner k's vertex index of every face (``GBuffer.faces_t``).
    area2 : (F,) float64
        Doubled signed area of each face on the raster, relative to corner 0; < 0 for
        front faces (raster y points down).
    order : (3, F) int8
        The corner slots (0, 1, 2) sorted by raster y: top, middle, bottom (a stable
        sort). Set for the faces that reach the span stage, so for every face that can
        win a pixel; 0 elsewhere.
    thin : list of (k,) intp
        Ids of the faces that can win a pixel and are thin (``THIN_FACE``), one array per
        face batch.
    """

    X: np.ndarray
    Y: np.ndarray
    faces_t: np.ndarray
    area2: np.ndarray
    order: np.ndarray
    thin: list = field(default_factory=list)

    def vid(self, face) -> list[np.ndarray]:
        """The vertex ids of the faces ``face`` (an index array or a slice), corner by
        corner: three (k,) intp arrays."""
        return [self.faces_t[k][face] for k in range(3)]

    def corners(self, face) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Corner coordinates x, y of the faces ``face`` (an index array or a slice): two
        lists of three (k,) float64 arrays, one per corner (1-D arrays: selecting faces
        from them later is a 1-D gather, and no (3, k) stack is copied)."""
        vid = self.vid(face)
        return [self.X[v] for v in vid], [self.Y[v] for v in vid]

    def planes(self, face: np.ndarray, vid: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
        """Barycentric planes of the faces ``face`` (k,): (a1, b1, a2, b2, x0, y0), each
        (k,) float64, with w_k(p) = a_k (p_x - x0) + b_k (p_y - y0) for corners k = 1, 2,
        relative to corner 0 (docs/numerics.md: float64 set-up relative to one vertex).

        Built for the faces asked for only: a fine mesh has more faces than a frame
        has runs. Degenerate faces give non-finite values; they never win a pixel.
        """
        if vid is None:
            vid = self.vid(face)
        # gathered one by one: stacking them as ``corners`` does would copy them again
        X, Y = self.X, self.Y
        x0, y0 = X.take(vid[0]), Y.take(vid[0])
        ex1, ey1 = X.take(vid[1]), Y.take(vid[1])
        ex2, ey2 = X.take(vid[2]), Y.take(vid[2])
        ex1 -= x0
        ey1 -= y0
        ex2 -= x0
        ey2 -= y0
        inv = self.area2.take(face)
        with np.errstate(divide="ignore", invalid="ignore"):
            np.divide(1.0, inv, out=inv)
            ey2 *= inv                                   # a1
            ex2 *= inv
            np.negative(ex2, out=ex2)                    # b1 = -(ex2 / area2), the same bits as (-ex2) / area2
            ey1 *= inv
            np.negative(ey1, out=ey1)                    # a2
            ex1 *= inv                                   # b2
        return ey2, ex2, ey1, ex1, x0, y0


@dataclass(frozen=True, eq=False)
class RunFields:
    """Per-run fields shared by ``Runs`` (all R runs) and ``RunChunk`` (a slice of them,
    k = b - a runs), so a pass may read them from either.

    Attributes
    ----------
    length : (k,) intp
    face : (k,) intp
        Face drawing the run.
    row, col : (k,) intp
        Row and first column.
    vid : (3, k) intp
        Vertex indices of the run's face.
    w1, w2 : (k,) float64
        Screen-space barycentric weights of corners 1 and 2 at the first pixel's
        centre (corner 0 has 1 - w1 - w2).
    dw1, dw2 : (k,) float64
        Their change per pixel to the right.
    """

    length: np.ndarray
    face: np.ndarray
    row: np.ndarray
    col: np.ndarray
    vid: np.ndarray
    w1: np.ndarray
    w2: np.ndarray
    dw1: np.ndarray
    dw2: np.ndarray

    def lerp(self, c0: np.ndarray, c1: np.ndarray, c2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Start value and step (v0, dv), each (k,), of the screen-space interpolation
        sum_k w_k c_k of per-run corner values c0, c1, c2 (k,)."""
        return self._lerp(c0, c1, c2, step=True)

    def _lerp(self, c0, c1, c2, step: bool):
        e1, e2 = c1 - c0, c2 - c0
        v0 = e1 * self.w1
        v0 += c0
        v0 += e2 * self.w2
        if not step:
            return v0, None
        e1 *= self.dw1                    # e1, e2 are this call's own temporaries
        e2 *= self.dw2
        e1 += e2
        return v0, e1


@dataclass(frozen=True, eq=False)
class RunChunk(RunFields):
    """Runs a..b of the G-buffer and their covered pixels lo..hi.

    The shading passes work one chunk at a time, so their per-run and per-pixel
    temporaries stay small (cache-resident, and reused by the allocator instead of
    faulting in fresh pages) whatever the image size. The per-run fields (see
    ``RunFields``) are views of ``Runs``'s, k = b - a of them; per-pixel fields have
    m = hi - lo entries.

    Attributes
    ----------
    a, b, lo, hi : int
    offset : (m,) float64
        Each pixel's column relative to its run's first column.
    index : (m,) intp or None
        Each pixel's run, relative to a; None where runs are long and ``np.repeat``
        is used instead, or where every run is one pixel.
    unit : bool
        Every run is one pixel (m = k): per-run values are per-pixel values, and a pass
        may skip everything that only matters along a run.
    """

    a: int
    b: int
    lo: int
    hi: int
    offset: np.ndarray
    index: np.ndarray | None
    unit: bool = False

    def lerp(self, c0: np.ndarray, c1: np.ndarray, c2: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """As ``RunFields.lerp``; on unit chunks the step is not computed and dv is None
        (a one-pixel run has no step)."""
        return self._lerp(c0, c1, c2, step=not self.unit)

    def repeat(self, per_run: np.ndarray) -> np.ndarray:
        """Per-run values (k,) -> per-pixel values (m,), constant along each run
        (``np.repeat`` or a gather, as ``_spread_index`` chose; a copy on unit chunks).
        The result is the caller's own, to update in place."""
        if self.unit:
            return per_run.copy()
        return _spread(per_run, self.length, self.index)

    def expand(self, v0: np.ndarray, dv: np.ndarray | None) -> np.ndarray:
        """Per-pixel values (m,) float64 of a quantity linear along each run:
        ``v0 + dv * offset``, with v0, dv (k,) its value at the first pixel and its step.
        On unit chunks this is ``v0`` itself (callers pass their own temporaries, as
        ``lerp`` returns them) and dv is ignored."""
        if self.unit:
            return v0
        out = self.repeat(dv)
        out *= self.offset
        out += self.repeat(v0)
        return out


@dataclass(frozen=True, eq=False)
class Runs(RunFields):
    """The covered pixels as runs: maximal stretches of consecutive columns of one row
    drawn by one face (a triangle is convex, so a visible span is split only where
    another face occludes part of it). Where those would average under ``_UNIT_RUNS``
    pixels, every covered pixel is a run of its own instead (``unit``).

    Everything that is linear in screen space along a row is evaluated once per run
    and expanded as ``v0 + dv * offset`` (docs/performance.md, "run-length gathers"), one
    ``RunChunk`` at a time. The per-run fields (see ``RunFields``) cover all R runs.

    Attributes
    ----------
    start : (R,) intp
        Index (into the covered pixels) of each run's first pixel.
    n : int
        Number of covered pixels.
    unit : bool
        Every run is one pixel (R = n).
    threads : int
        Threads that build the chunks and run ``map`` (the G-buffer's; 1 in a band).
    """

    start: np.ndarray
    n: int
    unit: bool = False
    threads: int = 1

    @cached_property
    def chunks(self) -> list[RunChunk]:
        """Consecutive chunks of whole runs, about ``RUN_CHUNK`` pixels and at most
        ``RUN_CHUNK_RUNS`` runs each (a longer run is a chunk of its own).

        Where they are cut depends on the runs alone, never on ``threads`` (a pass's result
        may depend on its chunks: slerp clips a chunk's span parameters only if one leaves
        [0, 1]); with threads, consecutive groups of chunks are built on ``threads`` threads.
        """
        n_runs = self.start.size
        bounds, a = [], 0
        while a < n_runs:                                   # a loop over chunks, not runs
            b = int(np.searchsorted(self.start, self.start[a] + RUN_CHUNK))
            b = min(max(b, a + 1), a + RUN_CHUNK_RUNS)
            bounds.append((a, b))
            a = b
        threads = self._threads
        built = thread_map(lambda group: [self._chunk(a, b) for a, b in group], _groups(bounds, threads), threads)
        return [c for group in built for c in group]

    def groups(self, max_runs: int) -> list[list[RunChunk]]:
        """``chunks`` in consecutive groups of at most ``max_runs`` runs (a chunk with more is a
        group of its own).

        For a pass's per-run set-up: where runs are one or two pixels (fine meshes) a chunk holds
        ``RUN_CHUNK_RUNS`` runs, and the set-up's dozens of NumPy calls a chunk cost about as much
        in call overhead as in arithmetic; set up over a group, then expanded chunk by chunk, the
        same values come out (every per-run value is the run's own).
        """
        groups, group, count = [], [], 0
        for c in self.chunks:                               # a loop over chunks, not runs
            if group and count + (c.b - c.a) > max_runs:
                groups.append(group)
                group, count = [], 0
            group.append(c)
            count += c.b - c.a
        if group:
            groups.append(group)
        return groups

    @property
    def _threads(self) -> int:
        """The threads worth using on these runs: ``threads``, or 1 below ``MIN_BAND_PIXELS`` each."""
        return self.threads if self.n >= MIN_BAND_PIXELS * self.threads else 1

    def _chunk(self, a: int, b: int) -> RunChunk:
        length = self.length[a:b]
        lo = int(self.start[a])
        hi = lo + int(length.sum())
        unit = hi - lo == b - a
        if unit:
            offset, index = np.zeros(hi - lo), None
        else:
            offset = np.arange(hi - lo, dtype=np.float64)
            index = _spread_index(length)
            offset -= _spread((self.start[a:b] - lo).astype(np.float64), length, index)
        return RunChunk(a=a, b=b, lo=lo, hi=hi, length=length, face=self.face[a:b],
                        row=self.row[a:b], col=self.col[a:b], vid=self.vid[:, a:b],
                        w1=self.w1[a:b], w2=self.w2[a:b], dw1=self.dw1[a:b], dw2=self.dw2[a:b],
                        offset=offset, index=index, unit=unit)

    def map(self, kernel) -> np.ndarray:
        """(n,) float64 filled chunk by chunk with ``kernel(chunk) -> (m,)`` (on ``threads``
        threads, consecutive groups of chunks each: ``kernel`` must be thread-safe then)."""
        out = np.empty(self.n)

        def fill(group):
            for c in group:
                out[c.lo:c.hi] = kernel(c)

        thread_map(fill, _groups(self.chunks, self._threads), self._threads)
        return out

    def pixels_of(self, runs: np.ndarray) -> np.ndarray:
        """Indices (k,) intp of the covered pixels of the runs ``runs`` (m,), in order."""
        if runs.size == 0:                  # the common case in the passes: no hard run
            return np.zeros(0, dtype=np.intp)
        length = self.length[runs]
        first = np.cumsum(length) - length
        return np.repeat(self.start[runs] - first, length) + np.arange(int(length.sum()), dtype=np.intp)


@dataclass(frozen=True, eq=False, repr=False)
class GBuffer:
    """Everything the shading passes need, and nothing they do not.

    Per-pixel fields are flat, over the ``n`` covered pixels only, sorted by
    pixel index (structure of arrays). Everything but ``pixel`` and ``face`` is
    built on first use (deferred: a pass that never asks for the weights, say,
    never pays for them).

    Attributes
    ----------
    pixel : (n,) intp
        Flat (row-major) indices of the covered pixels.
    face : (n,) intp
        Triangle per covered pixel.
    face_sign : (F,) float64
        +1 for front-facing triangles, -1 for back-facing ones drawn two-sided
        (their normals are flipped toward the viewer).
    xy : (V, 2) float64
        Raster positions of the vertices (for scanline-form modes).
    inv_w : (V,) float64
        1 / view depth of the vertices (perspective), ones (orthographic).
    view_depth : (V,) float64
        View depth of the vertices.
    faces : (F, 3) intp
    perspective : bool
    size : (W, H)
    stats : RasterStats
    culled : bool
        Back faces were culled (so every drawn triangle is front-facing).
    setup : FaceSetup
        Per-face raster set-up: vertex raster coordinates, corner order by raster y,
        doubled areas, thin faces.

    Lazy attributes
    ---------------
    pixel_chunk : int
        Covered pixels per batch for a pass's per-pixel work outside the runs (its hard
        pixels, say), so its temporaries stay as small as a ``RunChunk``'s:
        ``RUN_CHUNK``, read when asked.
    thin_pixels : (k,) intp
        The covered pixels drawn by thin faces (``THIN_FACE``), which the run-based
        passes recompute per pixel with the clamped ``weights_at``.
    thin_runs : (k,) intp
        The run of each of those pixels.
    runs : Runs
        The covered pixels grouped into runs of one face on one row.
    weights : (3, n) float64
        Interpolation weights of the three corners: barycentric at the pixel
        centre, clamped to >= 0 and renormalised; perspective-correct for a
        perspective camera. ``weights_at(idx)`` gives them for a subset.
    rows, cols : (n,) intp
    corners : (3, n) intp
    face_id : (H, W) int64, -1 = background.
    depth : (H, W) float32, ``inf`` for background.
    mask : (H, W) bool
    """

    pixel: np.ndarray
    face: np.ndarray
    face_sign: np.ndarray
    xy: np.ndarray
    inv_w: np.ndarray
    view_depth: np.ndarray
    faces: np.ndarray
    perspective: bool
    size: tuple
    stats: RasterStats
    setup: FaceSetup
    culled: bool = False
    threads: int = 1

    def __repr__(self) -> str:
        view = "perspective" if self.perspective else "orthographic"
        return (f"<GBuffer {self.size[0]}x{self.size[1]}, {len(self.pixel)} px covered, {len(self.faces)} faces, "
                f"{view}{', back faces culled' if self.culled else ''}>")

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape (H, W)."""
        return self.size[1], self.size[0]

    @property
    def faces_t(self) -> np.ndarray:
        """(3, F) intp, corner k of every face."""
        return self.setup.faces_t

    @property
    def pixel_chunk(self) -> int:
        """Covered pixels per batch of per-pixel work: ``RUN_CHUNK``, read at call time."""
        return RUN_CHUNK

    # the image-shaped fields: the whole image here, a band's segment of it in ``GBufferBand``
    @property
    def _canvas(self) -> tuple[int, tuple, np.ndarray]:
        """Pixels of the image-shaped fields, their shape, and the covered pixels' places in them."""
        return self.size[0] * self.size[1], self.shape, self.pixel

    @cached_property
    def face_id(self) -> np.ndarray:
        size, shape, where = self._canvas
        out = np.full(size, -1, dtype=np.int64)
        out[where] = self.face
        return out.reshape(shape)

    @cached_property
    def _rows_cols(self) -> tuple[np.ndarray, np.ndarray]:
        return self._divmod(self.pixel)

    @property
    def rows(self) -> np.ndarray:
        return self._rows_cols[0]

    @property
    def cols(self) -> np.ndarray:
        return self._rows_cols[1]

    def _divmod(self, pixel):
        width = self.size[0]
        if width & (width - 1) == 0:                  # a power of two: shifts and masks, no division
            return pixel >> (width.bit_length() - 1), pixel & (width - 1)
        return np.divmod(pixel, width)

    @cached_property
    def corners(self) -> np.ndarray:
        ft = self.faces_t
        return np.stack([ft[0][self.face], ft[1][self.face], ft[2][self.face]])

    @cached_property
    def mask(self) -> np.ndarray:
        size, shape, where = self._canvas
        out = np.zeros(size, dtype=bool)
        count = self.threads if where.size >= MIN_BAND_PIXELS * self.threads else 1
        cuts = [i * where.size // count for i in range(count + 1)]

        def mark(i):                  # disjoint pixels: the threads never write the same byte
            out[where[cuts[i]:cuts[i + 1]]] = True

        thread_map(mark, range(count), self.threads)
        return out.reshape(shape)

    @cached_property
    def depth(self) -> np.ndarray:
        # the weights are perspective-correct when the camera is, so view depth
        # interpolates linearly with them in both projections
        w, c = self.weights, self.corners
        d = w[0] * self.view_depth[c[0]] + w[1] * self.view_depth[c[1]] + w[2] * self.view_depth[c[2]]
        size, shape, where = self._canvas
        out = np.full(size, np.inf, dtype=np.float32)
        out[where] = d
        return out.reshape(shape)

    @cached_property
    def all_front(self) -> bool:
        """True when every drawn triangle is front-facing (no normal needs flipping)."""
        if self.culled or bool(np.all(self.face_sign > 0)):
            return True
        return bool(np.all(self.face_sign[self.face] > 0))

    @cached_property
    def runs(self) -> Runs:
        pixel, face = self.pixel, self.face
        n = pixel.size
        width = self.size[0]
        # bands of whole rows (a run never crosses a row), each on a thread: where the runs
        # start, then (once the mean run length decides ``unit``) their fields
        cuts = self._row_cuts(self.threads if n >= MIN_BAND_PIXELS * self.threads else 1)
        bands = list(zip(cuts[:-1], cuts[1:]))

        def starts(band):
            lo, hi = band
            start = np.ones(hi - lo, dtype=bool)
            if hi - lo > 1:
                np.not_equal(face[lo + 1:hi], face[lo:hi - 1], out=start[1:])
                # every row change is at some row's first covered pixel; within a row a face's
                # pixels are contiguous unless another face occludes some, which changes face
                rows = np.arange(pixel[lo] // width, pixel[hi - 1] // width + 1)
                first_of_row = np.searchsorted(pixel[lo:hi], rows * width)
                start[first_of_row[first_of_row < hi - lo]] = True
            first = np.flatnonzero(start)
            if lo:
                first += lo
            return first

        firsts = thread_map(starts, bands, self.threads)
        unit = n < _UNIT_RUNS * sum(f.size for f in firsts)

        def fields(i):
            lo, hi = bands[i]
            if unit:                                  # every pixel a run of its own
                first = np.arange(lo, hi)
                length = np.ones(hi - lo, dtype=np.intp)
                rface = face[lo:hi]
                row, col = self._divmod(pixel[lo:hi])
            else:
                first = firsts[i]
                length = np.diff(first, append=hi)
                rface = face[first]
                row, col = self._divmod(pixel[first])
            ft = self.faces_t
            vid = np.empty((3, rface.size), dtype=np.intp)
            for k in range(3):
                # mode='clip': with out= and the default mode='raise', NumPy gathers through a
                # buffer (about 2x slower here); the face ids are valid, so nothing is clipped
                ft[k].take(rface, out=vid[k], mode="clip")
            # barycentric weights at the first pixel's centre from the per-face planes,
            # the same formula as ``weights_at``, relative to corner 0
            a1, b1, a2, b2, x0, y0 = self.setup.planes(rface, vid)
            qx = col + (0.5 - x0)
            qy = row + (0.5 - y0)
            return first, length, rface, row, col, vid, a1 * qx + b1 * qy, a2 * qx + b2 * qy, a1, a2

        parts = thread_map(fields, range(len(bands)), self.threads)
        if len(parts) == 1:
            merged = parts[0]
        else:                                         # the ten fields put together, on threads too
            merged = thread_map(lambda p: np.concatenate(p, axis=-1), list(zip(*parts)), self.threads)
        first, length, rface, row, col, vid, w1, w2, dw1, dw2 = merged
        return Runs(start=first, length=length, face=rface, row=row, col=col, vid=vid,
                    w1=w1, w2=w2, dw1=dw1, dw2=dw2, n=n, unit=unit, threads=self.threads)

    def _row_cuts(self, count: int) -> list[int]:
        """Covered-pixel indices [0, ..., n] that cut the covered pixels into at most ``count``
        bands of whole rows, of about equal pixels."""
        n, width = self.pixel.size, self.size[0]
        if count <= 1 or n == 0:
            return [0, n]
        rows = self.pixel[np.arange(1, count) * n // count] // width     # a row in each cut's band
        cuts = np.searchsorted(self.pixel, rows * width)                 # ... cut at its first pixel
        return np.unique(np.concatenate([[0], cuts, [n]])).tolist()

    @cached_property
    def weights(self) -> np.ndarray:
        n = self.face.size
        count = self.threads if n >= MIN_BAND_PIXELS * self.threads else 1
        if count == 1:
            return self.weights_at(None)
        out = np.empty((3, n))
        cuts = [i * n // count for i in range(count + 1)]

        def part(i):                  # per pixel: any cut gives the same bits
            sl = slice(cuts[i], cuts[i + 1])
            self._weights(self.face[sl], *self._divmod(self.pixel[sl]), out=out[:, sl])

        thread_map(part, range(count), self.threads)
        return out

    @property
    def thin_pixels(self) -> np.ndarray:
        return self._thin[0]

    @property
    def thin_runs(self) -> np.ndarray:
        """(k,) intp, the run of each of ``thin_pixels``."""
        return self._thin[1]

    @cached_property
    def _thin(self) -> tuple[np.ndarray, np.ndarray]:
        """The covered pixels (k,) intp drawn by thin faces, and the run (k,) intp of each."""
        if not self.setup.thin:                      # the common case: no thin face drawn
            return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
        thin = np.zeros(self.faces_t.shape[1], dtype=bool)
        for ids in self.setup.thin:
            thin[ids] = True
        runs = self.runs
        which = np.flatnonzero(thin.take(runs.face))      # per run: fewer than pixels (take: 25% faster)
        return runs.pixels_of(which), np.repeat(which, runs.length[which])

    def weights_at(self, idx: np.ndarray | None) -> np.ndarray:
        """Interpolation weights (3, k) float64 of the covered pixels ``idx`` (all when None).

        Barycentric at the pixel centre from the per-face planes, clamped to >= 0
        and renormalised (docs/numerics.md), then made perspective-correct for a
        perspective camera.
        """
        if idx is None:
            face, rows, cols = self.face, self.rows, self.cols
        else:                                   # a few pixels: no (n,) rows and columns
            face, (rows, cols) = self.face[idx], self._divmod(self.pixel[idx])
        return self._weights(face, rows, cols, np.empty((3, face.size)))

    def _weights(self, face, rows, cols, out) -> np.ndarray:
        """``weights_at`` of the pixels of faces ``face`` at ``rows``, ``cols`` (k,), into ``out``
        (3, k): each pixel's weights from its own face and centre alone."""
        n_faces = self.faces_t.shape[1]
        if n_faces <= face.size:        # fewer faces than pixels: set up per face, gather per pixel
            a1, b1, a2, b2, x0, y0 = (p[face] for p in self.setup.planes(np.arange(n_faces)))
        else:
            a1, b1, a2, b2, x0, y0 = self.setup.planes(face)
        qx, qy = cols + (0.5 - x0), rows + (0.5 - y0)
        weights = out
        np.add(a1 * qx, b1 * qy, out=weights[1])
        np.add(a2 * qx, b2 * qy, out=weights[2])
        np.subtract(1.0, weights[1], out=weights[0])
        weights[0] -= weights[2]
        # clamp and renormalise; only pixels with a negative weight need it
        if face.size and weights.min() < 0:
            low = np.flatnonzero((weights < 0).any(axis=0))
            wl = np.maximum(weights[:, low], 0.0)
            weights[:, low] = wl / wl.sum(axis=0)
        if self.perspective:
            # perspective-correct: weight_k / w_k, renormalised (1/w is screen-linear)
            ft = self.faces_t
            for k in range(3):
                weights[k] *= self.inv_w[ft[k][face]]
            weights /= weights.sum(axis=0)
        return weights

    @cached_property
    def perspective_q(self) -> np.ndarray:
        """(n,) float64: sum_k w_k / z_k with screen-space weights, the denominator of
        perspective-correct interpolation (Heckbert & Moreton 1991); ones when orthographic."""
        if not self.perspective:
            return np.ones(self.face.size)
        q = self.inv_w
        return self.runs.map(lambda c: c.expand(*c.lerp(q[c.vid[0]], q[c.vid[1]], q[c.vid[2]])))

    def interpolate_runs(self, c0: np.ndarray, c1: np.ndarray, c2: np.ndarray) -> np.ndarray:
        """Per-pixel interpolation (n,) float64 of per-run corner values c0, c1, c2 (R,),
        perspective-correct for a perspective camera.

        Screen-linear along every run, so set up once per run and expanded; in
        perspective, value / z and 1 / z are screen-linear and divided per pixel
        (Heckbert & Moreton 1991). The pixels of thin faces (``THIN_FACE``) are
        interpolated per pixel with the clamped, renormalised ``weights_at`` instead.
        """
        corner = c0, c1, c2
        if self.perspective:
            q = self.inv_w
            vid = self.runs.vid
            c0, c1, c2 = c0 * q[vid[0]], c1 * q[vid[1]], c2 * q[vid[2]]
        out = self.runs.map(lambda c: c.expand(*c.lerp(c0[c.a:c.b], c1[c.a:c.b], c2[c.a:c.b])))
        if self.perspective:
            out /= self.perspective_q
        thin, run = self._thin
        for a in range(0, thin.size, RUN_CHUNK):     # per pixel, with the clamped weights
            p, r = thin[a:a + RUN_CHUNK], run[a:a + RUN_CHUNK]
            w = self.weights_at(p)
            out[p] = w[0] * corner[0][r] + w[1] * corner[1][r] + w[2] * corner[2][r]
        return out

    def interpolate(self, values: np.ndarray) -> np.ndarray:
        """Per-pixel interpolation (n,) float64 of per-vertex ``values`` (V,); see
        ``interpolate_runs``."""
        vid = self.runs.vid
        return self.interpolate_runs(values[vid[0]], values[vid[1]], values[vid[2]])

    def scatter(self, values: np.ndarray, background: float = 0.0) -> np.ndarray:
        """Place per-pixel ``values`` (n,) or (n, k) into an (H, W) or (H, W, k) float64 image
        (in a ``GBufferBand``, its segment of the image: (m,) or (m, k))."""
        size, shape, _ = self._canvas
        if background == 0.0 and not np.signbit(background):
            # the same +0.0 everywhere, 15-20% faster than np.full: calloc's pages come zeroed
            out = np.zeros((size,) + values.shape[1:], dtype=np.float64)
        else:
            out = np.full((size,) + values.shape[1:], background, dtype=np.float64)
        # ``pixel`` is sorted, so the coverage mask selects the same places in the same
        # order; boolean assignment is about 30% faster than the index scatter here
        out[self.mask.reshape(-1)] = values
        return out.reshape(shape + values.shape[1:])

    def owns(self, faces: np.ndarray) -> np.ndarray:
        """(k,) bool: which of the drawn faces ``faces`` (k,) this G-buffer counts as its own.

        Every one here; in a ``GBufferBand``, those whose first covered pixel lies in the band.
        A pass that reports a count of faces counts the ones it owns, so that the counts of
        the bands of one frame add up to the frame's."""
        return np.ones(np.shape(faces), dtype=bool)

    def bands(self, count: int) -> tuple[GBufferBand, ...]:
        """The covered pixels cut into at most ``count`` consecutive bands (``GBufferBand``), for
        a pass to run on each on its own thread; () when there is one band or none.

        With the runs built, the bands are cut between ``Runs.chunks``, so every band's chunks
        are the whole G-buffer's (a pass's result may depend on its chunks); without, anywhere
        (the per-pixel passes are per pixel). Bands have about equal pixels and at least
        ``MIN_BAND_PIXELS`` each. The fields the bands share (the coverage mask, ``all_front``,
        the thin pixels) are built here, before any band runs.
        """
        n = self.pixel.size
        count = min(int(count), n // max(1, MIN_BAND_PIXELS))
        if count <= 1:
            return ()
        self.mask, self.all_front                               # noqa: B018  (built once, shared)
        runs = self.__dict__.get("runs")
        if runs is not None:
            chunks = runs.chunks
            self._thin                                          # noqa: B018
            los = np.array([c.lo for c in chunks])
            k = np.unique(np.searchsorted(los, np.arange(1, count) * n / count))
            k = [0] + [int(i) for i in k if 0 < i < len(chunks)] + [len(chunks)]
            spans = [(chunks[k0].lo, chunks[k1 - 1].hi, (k0, k1), (chunks[k0].a, chunks[k1 - 1].b))
                     for k0, k1 in zip(k[:-1], k[1:])]
        else:
            cuts = [i * n // count for i in range(count + 1)]
            spans = [(lo, hi, None, None) for lo, hi in zip(cuts[:-1], cuts[1:])]
        if len(spans) <= 1:
            return ()
        shared = _BandShared(self, tuple((lo, hi) for lo, hi, _, _ in spans))
        starts = [0] + [int(self.pixel[lo]) for lo, _, _, _ in spans[1:]] + [self.size[0] * self.size[1]]
        return tuple(GBufferBand(pixel=self.pixel[lo:hi], face=self.face[lo:hi], face_sign=self.face_sign,
                                 xy=self.xy, inv_w=self.inv_w, view_depth=self.view_depth, faces=self.faces,
                                 perspective=self.perspective, size=self.size, stats=self.stats,
                                 setup=self.setup, culled=self.culled, threads=1, parent=self, index=i,
                                 lo=lo, hi=hi, chunk_range=chunk_range, run_range=run_range,
                                 segment=(starts[i], starts[i + 1]), shared=shared)
                     for i, (lo, hi, chunk_range, run_range) in enumerate(spans))


class _BandShared:
    """What the bands of one G-buffer share: which band owns each drawn face (``GBuffer.owns``),
    found once, under a lock, by the first band that asks; and the image of the pass running on
    them (``GBufferBand.canvas``)."""

    def __init__(self, parent: GBuffer, ranges: tuple):
        self.parent, self.ranges = parent, ranges
        self.lock = threading.Lock()
        self.first_band = None
        self.canvas = None
        self.taken = [False] * len(ranges)

    def owner(self) -> np.ndarray:
        """(F,) int: the first band drawing each face (-1 where no band does)."""
        with self.lock:
            if self.first_band is None:
                first = np.full(self.parent.faces_t.shape[1], -1, dtype=np.int32)
                for i in reversed(range(len(self.ranges))):          # the earliest band writes last
                    lo, hi = self.ranges[i]
                    first[self.parent.face[lo:hi]] = i
                self.first_band = first
            return self.first_band


@dataclass(frozen=True, eq=False, repr=False)
class GBufferBand(GBuffer):
    """One band of a ``GBuffer``: its covered pixels lo..hi, a ``GBuffer`` of its own for a pass
    to shade on its own thread (``GBuffer.bands``; docs/internals.md, "Bands").

    Every per-pixel field is the whole G-buffer's, sliced (``pixel``, ``face``, ``weights``,
    ``rows``, ``cols``, ``corners``, ``thin_pixels``), with indices relative to the band; its
    ``runs`` are the whole G-buffer's runs a..b, in the whole G-buffer's chunks. Its
    image-shaped fields (``mask``, ``face_id``, ``depth``, ``scatter``) are its segment of the
    flattened image, pixels ``segment[0]`` to ``segment[1]`` (one band's segment ends where the
    next band's begins), so a pass's image is the bands' segments end to end.

    Attributes
    ----------
    parent : GBuffer
    index : int
        The band's place among its G-buffer's bands.
    lo, hi : int
        Its covered pixels in the parent's.
    chunk_range, run_range : (int, int) or None
        Its chunks and runs in the parent's, when the parent's runs are built.
    segment : (int, int)
        Its flat image pixels [start, stop).
    """

    parent: GBuffer = None
    index: int = 0
    lo: int = 0
    hi: int = 0
    chunk_range: tuple | None = None
    run_range: tuple | None = None
    segment: tuple = (0, 0)
    shared: _BandShared = None

    def __repr__(self) -> str:
        return (f"<GBufferBand {self.index} of {self.parent!r}: covered pixels {self.lo}..{self.hi}, "
                f"image pixels {self.segment[0]}..{self.segment[1]}>")

    @property
    def _canvas(self) -> tuple[int, tuple, np.ndarray]:
        start, stop = self.segment
        return stop - start, (stop - start,), self.pixel - start

    def _parent_field(self, name: str):
        """The parent's lazy field ``name`` if it is built, else None (a band never builds one
        of its parent's fields: the bands run at the same time)."""
        return self.parent.__dict__.get(name)

    @cached_property
    def mask(self) -> np.ndarray:
        start, stop = self.segment
        return self.parent.mask.reshape(-1)[start:stop]

    @cached_property
    def all_front(self) -> bool:
        return self.parent.all_front

    @cached_property
    def _rows_cols(self) -> tuple[np.ndarray, np.ndarray]:
        whole = self._parent_field("_rows_cols")
        if whole is None:
            return self._divmod(self.pixel)
        return whole[0][self.lo:self.hi], whole[1][self.lo:self.hi]

    @cached_property
    def corners(self) -> np.ndarray:
        whole = self._parent_field("corners")
        return GBuffer.corners.func(self) if whole is None else whole[:, self.lo:self.hi]

    @cached_property
    def weights(self) -> np.ndarray:
        whole = self._parent_field("weights")
        return self.weights_at(None) if whole is None else whole[:, self.lo:self.hi]

    @cached_property
    def perspective_q(self) -> np.ndarray:
        whole = self._parent_field("perspective_q")
        return GBuffer.perspective_q.func(self) if whole is None else whole[self.lo:self.hi]

    @cached_property
    def runs(self) -> Runs:
        whole = self._parent_field("runs")
        if whole is None or self.run_range is None:
            raise RuntimeError("a band of the G-buffer reads its runs from the whole G-buffer's, which were not "
                               "built before the bands: a pass that reads the runs declares the stage 'runs' "
                               "(ModeSpec.needs)")
        a, b = self.run_range
        k0, k1 = self.chunk_range
        runs = Runs(start=whole.start[a:b] - self.lo, length=whole.length[a:b], face=whole.face[a:b],
                    row=whole.row[a:b], col=whole.col[a:b], vid=whole.vid[:, a:b], w1=whole.w1[a:b],
                    w2=whole.w2[a:b], dw1=whole.dw1[a:b], dw2=whole.dw2[a:b], n=self.hi - self.lo,
                    unit=whole.unit)
        # the whole G-buffer's chunks, renumbered from the band's first run and pixel
        runs.__dict__["chunks"] = [replace(c, a=c.a - a, b=c.b - a, lo=c.lo - self.lo, hi=c.hi - self.lo)
                                   for c in whole.chunks[k0:k1]]
        return runs

    @cached_property
    def _thin(self) -> tuple[np.ndarray, np.ndarray]:
        whole = self._parent_field("_thin")
        if whole is None:
            return GBuffer._thin.func(self)            # no thin face drawn, or no runs (raises)
        pixels, run = whole
        if pixels.size == 0:
            return whole
        inside = (pixels >= self.lo) & (pixels < self.hi)
        return pixels[inside] - self.lo, run[inside] - self.run_range[0]

    def owns(self, faces: np.ndarray) -> np.ndarray:
        return self.shared.owner()[faces] == self.index

    def bands(self, count: int) -> tuple:
        return ()

    @contextmanager
    def canvas(self, image: np.ndarray):
        """``with bands[0].canvas(image):`` the one pass running on this G-buffer's bands gets
        ``image`` (H W,) float64 to scatter into: each band's first scatter of per-pixel values
        (k,) writes its segment of ``image`` and returns that segment (a view), so the pass's
        image needs no copy (``pipeline.frame.shade_bands``); any other scatter allocates its own.
        Open for one pass at a time, around the pass's run on every band."""
        shared = self.shared
        shared.canvas, shared.taken = image, [False] * len(shared.ranges)
        try:
            yield image
        finally:
            shared.canvas = None

    def scatter(self, values: np.ndarray, background: float = 0.0) -> np.ndarray:
        canvas, shared = self.shared.canvas, self.shared
        if canvas is None or values.ndim != 1 or shared.taken[self.index]:
            return GBuffer.scatter(self, values, background)
        shared.taken[self.index] = True           # this band's thread alone touches its flag
        out = canvas[self.segment[0]:self.segment[1]]
        out.fill(background)
        out[self.mask] = values
        return out


def _edge(ax, ay, bx, by, px, py):
    """Edge function of p against the edge a -> b (a = upper endpoint).

    Positive when p lies right of the edge (larger x at p's row). Always called
    with the edge's upper endpoint first, so shared edges agree bit for bit.
    """
    return (px - ax) * (by - ay) - (py - ay) * (bx - ax)


def _edge_on_row(col, half, ax, dy, row_term):
    """``_edge`` at x = col + half on a span's row, with its row term (p_y - a_y) d_x
    given: the same operations in the same order, in place on one temporary."""
    e = col + half
    e -= ax
    e *= dy
    e -= row_term
    return e


def _spread_index(counts: np.ndarray) -> np.ndarray | None:
    """How per-span (or per-run) values reach their ``counts.sum()`` pixels: None when the
    spans are long on average, for ``np.repeat`` (which costs per span), else each
    pixel's span, for a gather (which costs per pixel); about 2x either way, measured at
    2048^2 on 360 and at 512^2 on 40k triangles."""
    return None if counts.sum() >= _LONG_RUNS * counts.size else np.repeat(np.arange(counts.size), counts)


def _spread(values: np.ndarray, counts: np.ndarray, index: np.ndarray | None) -> np.ndarray:
    """Per-span ``values`` (k,) -> per-pixel (counts.sum(),), with ``index`` from ``_spread_index``
    (``take``: the same values as indexing by the array, about twice as fast)."""
    return np.repeat(values, counts) if index is None else values.take(index)


def _cuts(ends: np.ndarray, budget: int) -> list[int]:
    """Boundaries [0, ..., n] that split n consecutive items, whose running totals are
    ``ends`` (n,) (a cumsum), into groups of about ``budget``: each group totals less than
    ``budget`` plus its first item."""
    n = ends.size
    if n == 0 or ends[-1] <= budget:
        return [0, n]
    cut = np.searchsorted(ends, np.arange(budget, int(ends[-1]), budget))
    return np.unique(np.concatenate([[0], cut, [n]])).tolist()


def _face_setup(xy, faces_t) -> FaceSetup:
    return FaceSetup(np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1]), faces_t,
                      np.empty(faces_t.shape[1]), np.zeros((3, faces_t.shape[1]), dtype=np.int8))


def _area2(x, y, out=None):
    """Doubled signed area (k,) of triangles with corners x, y (three (k,) arrays each),
    relative to corner 0 (docs/numerics.md: float64 set-up relative to one vertex); < 0 for
    front faces on the raster. Written into ``out`` when given."""
    a = x[1] - x[0]
    a *= y[2] - y[0]
    b = x[2] - x[0]
    b *= y[1] - y[0]
    return np.subtract(a, b, out=out)


def _first_row_at_or_below(y, height):
    """The first row (k,) float64 whose centre j + 1/2 is at or below raster y, clipped
    to [0, height]: ceil(y - 1/2), computed in place on ``y`` (a temporary)."""
    y -= 0.5
    np.ceil(y, out=y)
    return np.clip(y, 0, height, out=y)


def _sort3(y, x):
    """Sort three (y, x) corner columns by y with a stable 3-element network; also returns
    the corner slots (0, 1, 2) in sorted order, as int8 (for the passes that need them).

    Branch-free: y by ``np.minimum``/``np.maximum`` and x and the slots by an integer
    select on their bit patterns (``_swap_bits``), both exact. ``np.where`` on these
    masks cost 4x as much on a mesh whose corner order has no pattern (a scan, say),
    and 1.15x on a UV sphere's regular one.
    """
    ys, xs = list(y), [v.view(np.int64) for v in x]
    s0 = np.zeros(ys[0].shape, dtype=np.int8)
    ss = [s0, s0 + 1, s0 + 2]
    for i, j in ((0, 1), (1, 2), (0, 1)):
        s = (ys[i] > ys[j]).view(np.int8)                   # 0/1; equal keys keep their order
        ys[i], ys[j] = np.minimum(ys[i], ys[j]), np.maximum(ys[i], ys[j])
        xs[i], xs[j] = _swap_bits(s.astype(np.int64), xs[i], xs[j])
        ss[i], ss[j] = _swap_bits(s, ss[i], ss[j])
    return tuple(ys), tuple(v.view(np.float64) for v in xs), tuple(ss)


def _swap_bits(s, a, b):
    """(b, a) where s is 1 and (a, b) where it is 0, for integer arrays a, b and s in
    {0, 1}: exact in wrapping integer arithmetic, so float64 arrays viewed as int64 come
    back bit for bit."""
    d = b - a
    d *= s
    return a + d, b - d


def _edge_table(T, M, B):
    """The three edges of each face, from their upper endpoints: the long edge T->B,
    then T->M (bounding the upper half), then M->B (the lower half).

    Parameters
    ----------
    T, M, B : pairs (x, y) of (f,) float64, the corners sorted by raster y.

    Returns
    -------
    (a_x, a_y, d_x, d_y), each (3f,) float64, indexed by ``edge * f + face``; a is the
    upper endpoint and d = b - a.
    """
    ax = np.concatenate([T[0], T[0], M[0]])
    ay = np.concatenate([T[1], T[1], M[1]])
    dx = np.concatenate([B[0], M[0], B[0]])
    dx -= ax
    dy = np.concatenate([B[1], M[1], B[1]])
    dy -= ay
    return ax, ay, dx, dy


@dataclass(frozen=True, eq=False)
class _FaceBatch:
    """Faces start..stop after the per-face stage (``_set_up_faces``): the ones that can draw a
    row, with their rows, and (when the span stage follows at once) their corners.

    Attributes
    ----------
    gid : (k,) intp
        Ids of the faces kept: not degenerate, not culled, covering at least one row centre.
    j0, j1 : (k,) intp
        Their first row and the row past their last.
    x, y, d : lists of three (k,) float64, or None
        Raster x, y and depth of their corners, or None when the span stage gathers them again
        (threads: every batch is set up before any band draws, so they are not kept).
    degenerate, culled : int
        Faces of the batch dropped as degenerate and as back-facing.
    row_cost : (H,) float64 or None
        Estimated span-stage cost of the kept faces per row (``_ROW_COST``), to cut the rows
        into bands of equal work.
    """

    gid: np.ndarray
    j0: np.ndarray
    j1: np.ndarray
    x: list | None
    y: list | None
    d: list | None
    degenerate: int
    culled: int
    row_cost: np.ndarray | None = None


class _Tally:
    """Counts of one band's span stage, summed into ``RasterStats`` (not a stage's output: an
    accumulator inside ``rasterize``)."""

    def __init__(self):
        self.degenerate = self.culled = self.spans = self.fragments = 0
        self.thin: list[np.ndarray] = []


#: Relative cost of a fragment, of a span and of a face's span-stage set-up, measured per row
#: of the faces kept (in units of a fragment: about 12 ns here, with its z-resolve), which cut
#: the rows into bands of about equal work (``_row_bands``).
_ROW_COST = (1.0, 3.0, 6.0)


def _face_batches(n_faces: int, pixels: int, scale: int = 1) -> list[tuple[int, int]]:
    """The face batches ``(start, stop)`` of a mesh of ``n_faces`` on ``pixels`` pixels
    (``FACE_BATCH``, or ``FINE_FACE_BATCH`` for fine meshes, ``scale`` times that), read at call
    time."""
    batch = scale * (FINE_FACE_BATCH if n_faces >= FINE_FACES_PER_PIXEL * pixels else FACE_BATCH)
    return [(s, min(s + batch, n_faces)) for s in range(0, n_faces, batch)]


def _set_up_faces(setup: FaceSetup, depth01: np.ndarray, start: int, stop: int, height: int,
                  cull_back: bool, keep_corners: bool, cost: bool = False) -> _FaceBatch:
    """The per-face stage of faces start..stop: doubled areas (into ``setup.area2``),
    degenerate and back faces, and the rows each face covers; see ``_FaceBatch``."""
    faces_t = setup.faces_t
    x, y = setup.corners(slice(start, stop))
    area2 = _area2(x, y, out=setup.area2[start:stop])
    d = [depth01[faces_t[k, start:stop]] for k in range(3)]
    finite = np.isfinite(area2)
    for dk in d:
        finite &= np.isfinite(dk)
    degenerate = ~finite | (area2 == 0)
    keep = ~degenerate
    n_cull = 0
    if cull_back:
        culled = keep & (area2 > 0)          # front-facing is area2 < 0 on the y-down raster
        n_cull = int(np.count_nonzero(culled))
        keep &= ~culled
    n_deg = int(np.count_nonzero(degenerate))
    # rows whose centres lie in [y_min, y_max): drop faces that cover no row first
    with np.errstate(invalid="ignore"):
        j0, j1 = (_first_row_at_or_below(extreme(extreme(y[0], y[1]), y[2]), height)
                  for extreme in (np.minimum, np.maximum))
    keep &= j1 > j0
    fid = np.flatnonzero(keep)
    j0, j1 = j0[fid].astype(np.intp), j1[fid].astype(np.intp)
    if keep_corners:
        x, y, d = ([c[fid] for c in t] for t in (x, y, d))
    else:
        x = y = d = None
    row_cost = None
    if cost and fid.size:
        per_fragment, per_span, per_face = _ROW_COST
        rows = j1 - j0
        per_row = np.abs(area2[fid])
        per_row *= 0.5 * per_fragment            # pixels of the face, spread over its rows
        per_row /= rows
        per_row += per_span
        step = np.bincount(j0, per_row, height + 1)
        step -= np.bincount(j1, per_row, height + 1)
        row_cost = np.cumsum(step[:height])
        row_cost += per_face * np.bincount(j0, minlength=height)
    return _FaceBatch(fid + start, j0, j1, x, y, d, n_deg, n_cull, row_cost)


def _band_fragments(setup: FaceSetup, batch: _FaceBatch, depth01: np.ndarray, width: int, rows, near: bool,
                    base: int, tally: _Tally):
    """The fragments of one face batch on the rows ``rows`` = (r0, r1), in bounded batches.

    Yields ``(pixel - base, face, depth)``, three (k,) arrays (intp, intp, float64) per batch of
    fragments. Every value of a fragment is computed from its own face, row and span alone, so
    a band of rows yields exactly the fragments of those rows that the whole image would: the
    same pixels, faces and depth bits. The faces whose first row lies in the band record their
    corner order and thinness in ``setup`` and ``tally``, so each face does so once.
    """
    r0, r1 = rows
    gid, j0, j1 = batch.gid, batch.j0, batch.j1
    whole = gid.size == 0 or (r0 <= int(j0.min()) and int(j1.max()) <= r1)
    own = None                                        # every face's first row is in the band
    if whole and batch.x is not None:
        x, y, d = batch.x, batch.y, batch.d
    else:
        if not whole:
            sel = np.flatnonzero((j0 < r1) & (j1 > r0))
            gid, j0, j1 = gid[sel], j0[sel], j1[sel]
            own = j0 >= r0
            j0 = np.maximum(j0, r0)
            j1 = np.minimum(j1, r1)
        x, y = setup.corners(gid)
        d = [depth01[v] for v in setup.vid(gid)]
    if gid.size == 0:
        return
    # sort corners by y: T (top), M (middle), B (bottom)
    (yT, yM, yB), (xT, xM, xB), slots = _sort3(y, x)
    for k in range(3):
        if own is None:
            setup.order[k, gid] = slots[k]
        else:
            setup.order[k, gid[own]] = slots[k][own]
    # is M right of the long edge T->B? then the long edge bounds spans on the left
    long_left = _edge(xT, yT, xB, yB, xM, yM) > 0
    # depth plane, relative to vertex 0
    ex1, ey1 = x[1] - x[0], y[1] - y[0]
    ex2, ey2 = x[2] - x[0], y[2] - y[0]
    dd1, dd2 = d[1] - d[0], d[2] - d[0]
    den = setup.area2[gid]
    gx = (ey2 * dd1 - ey1 * dd2) / den
    gy = (ex1 * dd2 - ex2 * dd1) / den
    rows = j1 - j0
    total_rows = int(rows.sum())
    if total_rows == 0:
        return
    # ---- the three edges of every face, so that spans gather their bounding edges
    # from one 3f-sized table instead of choosing each field per span
    edges = _edge_table((xT, yT), (xM, yM), (xB, yB))
    n_f = len(gid)
    # thin faces (THIN_FACE): the sum of the squared edge lengths against |area2|
    sq = edges[2] * edges[2]
    sq += edges[3] * edges[3]
    sq = sq[:n_f] + sq[n_f:2 * n_f] + sq[2 * n_f:]
    if not np.isfinite(sq).all():
        # an edge between corners ~1e308 apart overflows although the doubled area,
        # taken relative to corner 0, did not: no edge function of it means anything,
        # so the face is dropped as degenerate (and every edge a span takes below is finite)
        bad = ~(np.isfinite(edges[2]) & np.isfinite(edges[3]))
        bad = bad[:n_f] | bad[n_f:2 * n_f] | bad[2 * n_f:]
        tally.degenerate += int(np.count_nonzero(bad if own is None else bad & own))
        rows[bad] = 0
        sq[bad] = 0.0
        total_rows = int(rows.sum())
        if total_rows == 0:
            return
    thin = sq > THIN_FACE * np.abs(den)
    if own is not None:
        thin &= own
    if thin.any():
        tally.thin.append(gid[thin])
    # spans in sub-batches of whole faces, each with fewer than SPAN_BATCH + H spans: tall
    # faces (a fine cylinder's sides) would otherwise make the span temporaries of one face
    # batch hundreds of MB
    row_ends = np.cumsum(rows)
    cuts = _cuts(row_ends, SPAN_BATCH)
    for f0, f1 in zip(cuts[:-1], cuts[1:]):
        # ---- spans: one per (triangle, row), for faces f0..f1 of the batch at a time
        s_tri = np.repeat(np.arange(f0, f1), rows[f0:f1])
        if s_tri.size == 0:                     # only faces dropped above
            continue
        first = row_ends[f0:f1] - rows[f0:f1]   # each face's first span, from f0's
        if f0:
            first -= row_ends[f0 - 1]
        s_row = np.repeat(j0[f0:f1] - first, rows[f0:f1])
        s_row += np.arange(s_tri.size)
        yc = s_row + 0.5
        # the short edge of the span's half: T->M (edge 1) above M, M->B (edge 2) below
        short = (yc >= yM[s_tri]).astype(np.intp)
        short += 1
        short *= n_f
        short += s_tri
        ll = long_left[s_tri]
        e_left = select_int(ll, s_tri, short)
        e_right = s_tri + short                              # the other one
        e_right -= e_left
        Lax, Lay, Ldx, Ldy = (t[e_left] for t in edges)
        Rax, Ray, Rdx, Rdy = (t[e_right] for t in edges)
        # edge functions E(p) = (p_x - a_x) d_y - (p_y - a_y) d_x, the same operations as
        # ``_edge`` (so shared edges agree bit for bit); each span end is fixed by evaluating
        # them next to an estimate of the edge's x at the row. Estimates outside the image are
        # clipped to [-1, W + 1] first, so the pixels evaluated are never in the image unless
        # the crossing is.
        cL = yc - Lay
        cR = yc - Ray
        if near:
            # The row term (p_y - a_y) d_x over d_y gives the estimate, a_x + row term / d_y,
            # within ~2^-52 |x| of the crossing, far under half a pixel here (corners within
            # ``NEAR_COORDINATE`` px), so only the pixel whose centre is nearest, floor(x),
            # can be misjudged: one exact edge function there decides each end. Every edge a
            # span takes has d_y > 0 (the row centre lies in its y range [a_y, b_y)) and
            # finite d (above), and the row term cannot overflow at these coordinates.
            cL *= Ldx
            cR *= Rdx
            xl = cL / Ldy
            xl += Lax
            xr = cR / Rdy
            xr += Rax
            # first inside column: centre on or right of the left edge (E >= 0)
            i0 = np.clip(xl, -1.0, width + 1.0, out=xl)
            np.floor(i0, out=i0)
            i0 += _edge_on_row(i0, 0.5, Lax, Ldy, cL) < 0          # pixel floor(xl) is outside
            # first outside column: centre on or right of the right edge (E >= 0)
            i1 = np.clip(xr, -1.0, width + 1.0, out=xr)
            np.floor(i1, out=i1)
            i1 += _edge_on_row(i1, 0.5, Rax, Rdy, cR) < 0          # pixel floor(xr) is inside
        else:
            # corners far outside the image: the estimate, from the slope, can be a pixel or
            # more off, so the two pixels either side of ceil(x - 1/2) are evaluated (found by
            # review: one evaluation at floor(x) missed a crossing 0.502 px from its estimate
            # with a corner 2^51.8 px away, and a row term that overflowed near 1e160 px
            # covered 48 pixels of a face that covers one)
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                xl = cL * (Ldx / Ldy)
                xl += Lax
                xr = cR * (Rdx / Rdy)
                xr += Rax
                for est in (xl, xr):            # 0 * inf from an overflowing slope
                    if np.isnan(est).any():
                        est[np.isnan(est)] = 0.0
                cL *= Ldx
                cR *= Rdx
            i0 = np.clip(xl, -1.0, width + 1.0, out=xl)
            i0 -= 0.5
            np.ceil(i0, out=i0)
            with np.errstate(invalid="ignore", over="ignore"):
                i0 -= _edge_on_row(i0, -0.5, Lax, Ldy, cL) >= 0    # pixel i0-1 is inside too
                i0 += _edge_on_row(i0, 0.5, Lax, Ldy, cL) < 0      # pixel i0 is outside
                i1 = np.clip(xr, -1.0, width + 1.0, out=xr)
                i1 -= 0.5
                np.ceil(i1, out=i1)
                i1 += _edge_on_row(i1, 0.5, Rax, Rdy, cR) < 0      # pixel i1 is still inside
                i1 -= _edge_on_row(i1, -0.5, Rax, Rdy, cR) >= 0    # pixel i1-1 is outside
        i0 = np.clip(i0, 0, width).astype(np.intp)
        i1 = np.clip(i1, 0, width).astype(np.intp)
        cols = np.maximum(i1 - i0, 0)
        tally.spans += s_tri.size
        # ---- fragments, in bounded batches of spans
        ends = np.cumsum(cols)
        n_total = int(ends[-1])
        tally.fragments += n_total
        if n_total == 0:
            continue
        s_face = gid[s_tri]
        # depth at each span's first pixel centre, relative to vertex 0:
        # d0 + gx (x - x0) + gy (y - y0)
        s_gx = gx[s_tri]
        s_d0 = i0 + 0.5
        s_d0 -= x[0][s_tri]
        s_d0 *= s_gx
        s_d0 += d[0][s_tri]
        dy0 = yc - y[0][s_tri]
        dy0 *= gy[s_tri]
        s_d0 += dy0
        s_pix0 = s_row * width + i0
        if base:
            s_pix0 -= base
        bounds = _cuts(ends, FRAGMENT_BATCH)
        for a, b in zip(bounds[:-1], bounds[1:]):
            c = cols[a:b]
            before = int(ends[a - 1]) if a else 0
            k = int(ends[b - 1]) - before
            if k == 0:
                continue
            # fragment j of span i sits at offset j - first[i]; repeat per-span
            # values once each instead of gathering per fragment (docs/performance.md)
            first = ends[a:b] - c
            if before:
                first -= before
            span = _spread_index(c)

            def spread(v):
                return _spread(v, c, span)
            pix = spread(s_pix0[a:b] - first)
            pix += np.arange(k, dtype=np.intp)
            # depth d0 + gx j at the span's j-th pixel: from the span's own values and j alone
            # (not the fragment's place in the batch), so any batching or band of rows gives the
            # same bits
            offset = np.arange(k, dtype=np.float64)
            offset -= spread(first.astype(np.float64))
            dep = spread(s_gx[a:b])
            dep *= offset
            dep += spread(s_d0[a:b])
            yield pix, spread(s_face[a:b]), dep


def fragments(xy: np.ndarray, depth01: np.ndarray, faces: np.ndarray, size, cull_back: bool = False,
              setup: FaceSetup | None = None):
    """Generate fragments in bounded batches.

    Parameters
    ----------
    xy : (V, 2) float64 raster coordinates.
    depth01 : (V,) float64 depth in [0, 1], affine in screen space.
    faces : (F, 3) integer vertex indices.
    size : (W, H)
    cull_back : bool
        Drop triangles that are back-facing on the raster.

    Yields
    ------
    pixel : (k,) intp flat pixel index; face : (k,) intp; depth : (k,) float64
        One batch of fragments at a time. The final item yielded is a
        ``RasterStats``.
    """
    width, height = size
    faces = np.asarray(faces, dtype=np.intp)
    if setup is None:
        setup = _face_setup(xy, np.ascontiguousarray(faces.T))
    tally = _Tally()
    near = _near(xy)
    for start, stop in _face_batches(len(faces), width * height):
        batch = _set_up_faces(setup, depth01, start, stop, height, cull_back, keep_corners=True)
        tally.degenerate += batch.degenerate
        tally.culled += batch.culled
        yield from _band_fragments(setup, batch, depth01, width, (0, height), near, 0, tally)
    setup.thin.extend(tally.thin)
    yield RasterStats(faces_in=len(faces), faces_degenerate=tally.degenerate, faces_culled=tally.culled,
                      spans=tally.spans, fragments=tally.fragments)


def _near(xy: np.ndarray) -> bool:
    """Every corner within ``NEAR_COORDINATE`` px (a NaN makes both tests false: its faces draw
    nothing anyway; inf is far)."""
    return not (xy.size and (xy.max() > NEAR_COORDINATE or xy.min() < -NEAR_COORDINATE))


def _resolve(zbuf: np.ndarray, pix: np.ndarray, face: np.ndarray, dep: np.ndarray) -> None:
    """Fold one batch of fragments into the packed z-buffer ``zbuf`` (its pixels ``pix``)."""
    if dep.size and not (dep.min() >= 0.0 and dep.max() <= 1.0):
        inside = (dep >= 0.0) & (dep <= 1.0)          # near/far clipping, per fragment
        pix, face, dep = pix[inside], face[inside], dep[inside]
    # packed key: float32 depth bits high, face id low; + 0.0 turns -0.0 into +0.0,
    # since only non-negative floats order like their bit patterns
    bits = dep.astype(np.float32)
    bits += np.float32(0.0)
    bits = bits.view(np.uint32)
    key = np.empty(pix.size, dtype=np.uint64)
    halves = key.view(np.uint32).reshape(-1, 2)
    halves[:, _HIGH] = bits
    halves[:, _LOW] = face
    # the minimum of the keys does not depend on the order they come in: any batching,
    # and any band of rows, resolves every pixel to the same face
    np.minimum.at(zbuf, pix, key)


def _covered(zbuf: np.ndarray, base: int) -> tuple[np.ndarray, np.ndarray]:
    """The covered pixels (k,) intp of a packed z-buffer that starts at pixel ``base``, and their
    faces (k,) intp: the key's low half, read through a uint32 view (no mask pass)."""
    pixel = np.flatnonzero(zbuf != _EMPTY)
    face = zbuf.view(np.uint32)[_LOW::2][pixel].astype(np.intp)
    if base:
        pixel += base
    return pixel, face


def _band_groups(batches: list[_FaceBatch], rows) -> list[_FaceBatch]:
    """The faces of ``batches`` that draw on ``rows`` (r0, r1), regrouped into batches of about
    ``BAND_FACES``: a band of a fine mesh keeps a few hundred faces of each batch, and a NumPy
    call on a few hundred elements costs its thread more in handing the GIL to the other thread
    than in work. Every fragment's values come from its own face, span and row alone, so the
    grouping changes nothing but the number of calls."""
    r0, r1 = rows
    out, gid, j0, j1, size = [], [], [], [], 0
    for b in batches:
        sel = np.flatnonzero((b.j0 < r1) & (b.j1 > r0))
        if sel.size:
            gid.append(b.gid[sel]), j0.append(b.j0[sel]), j1.append(b.j1[sel])
            size += sel.size
        if size >= BAND_FACES or (b is batches[-1] and size):
            out.append(_FaceBatch(np.concatenate(gid), np.concatenate(j0), np.concatenate(j1), None, None, None, 0, 0))
            gid, j0, j1, size = [], [], [], 0
    return out


def _row_bands(cost: np.ndarray, count: int) -> list[tuple[int, int]]:
    """Rows [0, H) cut into at most ``count`` bands (r0, r1) of about equal estimated cost
    (per row ``cost`` (H,)), or of equal rows where nothing is drawn."""
    height = cost.size
    cum = np.cumsum(cost)
    total = float(cum[-1]) if height else 0.0
    if total > 0:
        cuts = np.searchsorted(cum, total * np.arange(1, count) / count) + 1
    else:
        cuts = np.arange(1, count) * height // count
    edges = np.unique(np.clip(np.concatenate([[0], cuts, [height]]), 0, height)).tolist()
    return list(zip(edges[:-1], edges[1:]))


def _groups(items: list, count: int) -> list[list]:
    """``items`` in at most ``count`` consecutive groups of about equal length."""
    n = len(items)
    cuts = [i * n // count for i in range(count + 1)]
    return [items[a:b] for a, b in zip(cuts[:-1], cuts[1:]) if b > a]


def rasterize(xy: np.ndarray, depth01: np.ndarray, inv_w: np.ndarray, view_depth: np.ndarray,
              faces: np.ndarray, size, cull_back: bool = False, perspective: bool = False,
              faces_t: np.ndarray | None = None, threads: int = 1) -> GBuffer:
    """Rasterize triangles into a ``GBuffer``.

    Parameters
    ----------
    xy : (V, 2) float64
        Raster coordinates (x right, y down, pixels).
    depth01 : (V,) float64
        Depth in [0, 1], affine in screen space; fragments outside [0, 1] are
        clipped (the near and far planes).
    inv_w : (V,) float64
        1 / view depth (perspective) or ones (orthographic).
    view_depth : (V,) float64
        View-space depth, interpolated into ``GBuffer.depth``.
    faces : (F, 3) int
    size : (W, H)
    cull_back : bool
        Cull back faces (only for closed, consistently wound meshes with the
        camera outside; everything else is drawn two-sided).
    perspective : bool
        The camera is perspective: the G-buffer then interpolates perspective-correctly.
    faces_t : (3, F) intp, optional
        ``faces`` transposed and contiguous, when the caller has it cached (``Mesh.faces_t``).
    threads : int
        Threads to draw with (``thread_map``); the G-buffer keeps the count for the stages
        built from it. 1: no pool, everything in the calling thread. With more, the per-face
        stage runs over groups of face batches, then each thread draws a band of rows, each
        into its own rows of the z-buffer (docs/performance.md, "Threads over image bands").
        Any count gives the same G-buffer, bit for bit.

    Returns
    -------
    GBuffer
    """
    width, height = size
    faces = np.asarray(faces, dtype=np.intp)
    threads = max(1, int(threads))
    ft = np.ascontiguousarray(faces.T) if faces_t is None else faces_t    # (3, F): 1-D gathers
    setup = _face_setup(xy, ft)
    # bands of rows only where there is enough work for them: pixels, or faces to set up
    banded = threads > 1 and height > 1 and (width * height >= 2 * MIN_BAND_PIXELS * threads
                                              or len(faces) >= THREADED_BATCHES * FACE_BATCH * threads)
    if not banded:
        zbuf = np.full(width * height, _EMPTY, dtype=np.uint64)
        stats = None
        for item in fragments(xy, depth01, faces, size, cull_back, setup=setup):
            if isinstance(item, RasterStats):
                stats = item
                break
            _resolve(zbuf, *item)
        pixel, face = _covered(zbuf, 0)
        face_sign = np.where(setup.area2 > 0, -1.0, 1.0)
    else:
        pixel, face, face_sign, stats = _rasterize_bands(setup, xy, depth01, faces, size, cull_back, threads)
    # deferred: interpolation weights, runs and image-shaped fields are built by the
    # G-buffer on first use, for the passes that ask for them
    return GBuffer(pixel=pixel, face=face, face_sign=face_sign, xy=xy, inv_w=inv_w,
                   view_depth=view_depth, faces=faces, perspective=perspective, size=(width, height),
                   stats=stats, setup=setup, culled=bool(cull_back), threads=threads)


def _rasterize_bands(setup: FaceSetup, xy: np.ndarray, depth01: np.ndarray, faces: np.ndarray, size,
                     cull_back: bool, threads: int):
    """``rasterize`` on ``threads`` threads: the per-face stage over groups of face batches,
    then one band of rows per thread, each drawn into its own rows of the z-buffer.

    Returns
    -------
    pixel : (n,) intp; face : (n,) intp; face_sign : (F,) float64; stats : RasterStats
    """
    width, height = size
    near = _near(xy)
    groups = _groups(_face_batches(len(faces), width * height, THREADED_BATCHES), threads)

    face_sign = np.empty(len(faces))

    def set_up(group):
        out = []
        for s, e in group:
            out.append(_set_up_faces(setup, depth01, s, e, height, cull_back, keep_corners=False, cost=True))
            face_sign[s:e] = np.where(setup.area2[s:e] > 0, -1.0, 1.0)
        return out

    batches = [b for g in thread_map(set_up, groups, threads) for b in g]
    cost = np.zeros(height)
    for b in batches:
        if b.row_cost is not None:
            cost += b.row_cost
    zbuf = np.empty(width * height, dtype=np.uint64)     # each band fills its own rows

    def draw(rows):
        base = rows[0] * width
        zb = zbuf[base:rows[1] * width]
        zb.fill(_EMPTY)
        tally = _Tally()
        for group in _band_groups(batches, rows):
            for item in _band_fragments(setup, group, depth01, width, rows, near, base, tally):
                _resolve(zb, *item)
        return _covered(zb, base), tally

    bands = thread_map(draw, _row_bands(cost, threads), threads)
    tallies = [t for _, t in bands]
    for t in tallies:                                   # in band order
        setup.thin.extend(t.thin)
    pixel, face = thread_map(np.concatenate, [[p for (p, _), _ in bands], [f for (_, f), _ in bands]], threads)
    stats = RasterStats(faces_in=len(faces),
                        faces_degenerate=sum(b.degenerate for b in batches) + sum(t.degenerate for t in tallies),
                        faces_culled=sum(b.culled for b in batches), spans=sum(t.spans for t in tallies),
                        fragments=sum(t.fragments for t in tallies))
    return pixel, face, face_sign, stats
