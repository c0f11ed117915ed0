"""Native engine: a traced loop body compiled to SIMD C++ (``engine="native"``).

Used by the batched loop of ``vtolpc verify`` (:func:`vtolpc.sim.batch.batch_summaries`), by
:func:`vtolpc.simulate` (unperturbed runs, with per-step logs) and by
:func:`vtolpc.compile_feedback`.

XLA on the CPU runs the vmapped closed loop as a few dozen array kernels per step, each a pass
over memory that recomputes shared sub-expressions; about 1 us per vehicle-step on one core. The
loop body of one vehicle, however, is a straight-line program of some 3,000 scalar operations
(the eq. (6) feedback with its autodiff reference jet, four RK4 stages and the running
summaries) that fits in registers. This module compiles **that program** into C++ and runs it
over the batch, ``L`` vehicles per SIMD vector (the machine's width: 8 float64 / 16 float32 on
AVX-512, 4 / 8 on AVX2, 2 / 4 on the generic path; :func:`vtolpc.engines.toolchain.kernel_target`):

1. the body is traced by JAX (``jax.make_jaxpr``), so autodiff, the plugged-in modules and the
   summaries are exactly those of the XLA loop: the native engine does not re-implement any of
   the mathematics, it only executes the jaxpr;
2. :func:`~vtolpc.engines.scalarise.scalarize` evaluates the jaxpr symbolically, one C++ variable per array element
   (structural operations such as slices, broadcasts and stacks cost nothing; ``pjit``,
   ``custom_jvp_call`` and the RK stage ``scan`` are inlined; constants are folded, including
   the structural zeros of the tangents);
3. :func:`~vtolpc.engines.emit.emit` writes a kernel that loads the carry of ``L`` vehicles, applies the body
   ``n_iter`` times in registers and stores it back; GCC's vector extensions give one SIMD
   instruction per scalar operation; the vector math library of glibc (libmvec) supplies
   ``tanh``, ``exp``, ``log``, ``sin``, ``cos`` where it exists;
   the parameters (the float leaves of the controller and the plant: gains, inertia, target)
   are read by the kernel at run time, exact zeros folded, so one kernel serves every gain
   with the same zero pattern (:func:`structure_key`);
4. :class:`NativeLoop` (this module) compiles it once with the system's C++ compiler into a
   kernel cache (:mod:`vtolpc.engines.toolchain`), and runs it through :mod:`ctypes` (which
   releases the GIL, so threads run chunks side by side).

Rounding differs from XLA's (libmvec's ``tanh``, the order of some sums), by a few units in the
last place per operation, and a multiply and an add may be fused (``-ffp-contract=fast``, see
:mod:`vtolpc.engines.toolchain`). Integer operations follow XLA exactly, edge cases included
(:mod:`vtolpc.engines.integers`), and so do JAX's random streams (``fold_in``, ``split``,
``bits``, ``uniform``: bit for bit, :mod:`vtolpc.engines.random`; ``normal`` too on a kernel with
FMA, its ``erf_inv`` being XLA's own expansion, :mod:`vtolpc.engines.erfinv`). Tests compare the
two engines. A body that uses a primitive this module does not
know (``while`` loops, linear-algebra calls) or a value its lanes cannot hold (the 64-bit random
bits of a float64 draw in a float32 loop) raises :class:`NativeUnsupported`, naming it, and
``engine="auto"`` then runs the XLA loop.
"""

from __future__ import annotations

import ctypes
import threading

import jax
import numpy as np

from vtolpc.engines.emit import emit
from vtolpc.engines.errors import NativeUnsupported
from vtolpc.engines.scalarise import scalar_kinds, scalarize
from vtolpc.engines.toolchain import (
    build_cache_disabled,
    kernel_target,
    load_kernel,
    native_available,
    selected_isa,
)

__all__ = [
    "NativeLoop",
    "NativeUnsupported",
    "build_cache_disabled",
    "cached_loop",
    "clear_loop_cache",
    "native_available",
    "packed_call",
    "param_vector",
    "structure_key",
]


class NativeLoop:
    """A loop body ``carry -> carry`` (one vehicle) compiled to a SIMD kernel over a batch.

    Parameters
    ----------
    body : callable
        Pure function of a pytree ``carry`` returning a pytree of the same structure, shapes and
        dtypes (the body of the ``lax.scan`` of one sample).
    carry : pytree
        An example carry of **one** vehicle (only shapes and dtypes are used).
    float_dtype : ``numpy.float32`` or ``numpy.float64``, the floating-point type of the loop.

    Raises
    ------
    NativeUnsupported
        If the body uses a primitive the scalariser does not know, or no compiler works.
    """

    extras: dict  # compiled XLA executables that belong to the loop (:func:`vtolpc.engines.warm.warm_call`)
    warm_digest: str | None = None  # its structure key (:func:`vtolpc.engines.warm.warm_loop`)

    def __init__(self, body, carry, float_dtype, *, logged: bool = False, params=None):
        self.extras = {}
        ok, why = native_available()
        if not ok:  # before tracing: nothing to build with
            raise NativeUnsupported(why)
        self.float_dtype = np.dtype(float_dtype)
        self.logged = bool(logged)
        self.has_params = params is not None
        param_leaves, self.param_treedef = jax.tree_util.tree_flatten(params if self.has_params else ())
        param_leaves = [np.asarray(a) for a in param_leaves]
        self.param_key = structure_key(params, self.float_dtype) if self.has_params else None
        leaves, self.treedef = jax.tree_util.tree_flatten(carry)
        self.log_treedef = None
        n_par = len(param_leaves)

        def flat(*xs):
            c = jax.tree_util.tree_unflatten(self.treedef, list(xs[n_par:]))
            if self.has_params:
                new = body(jax.tree_util.tree_unflatten(self.param_treedef, list(xs[:n_par])), c)
            else:
                new = body(c)
            new, logs = new if self.logged else (new, ())
            new_leaves, new_def = jax.tree_util.tree_flatten(new)
            if new_def != self.treedef:
                raise NativeUnsupported("the loop body must return a carry of the same structure")
            log_leaves, self.log_treedef = jax.tree_util.tree_flatten(logs)
            return new_leaves + log_leaves

        closed = jax.make_jaxpr(flat)(*param_leaves, *leaves)
        prog, names, outputs, self.layout, self.log_layout = scalarize(closed, self.float_dtype, param_leaves)
        self.n_params = prog.n_params
        self.target = kernel_target(self.float_dtype)
        self.n_ops = len(prog.lines)
        lanes, mvec = self.target["lanes"], self.target["mvec"]
        self.source = emit(prog, names, outputs, lanes=lanes, mvec=mvec, log_layout=self.log_layout)
        self._load()

    _STATE = (
        "float_dtype",
        "logged",
        "has_params",
        "param_key",
        "log_treedef",
        "layout",
        "log_layout",
        "n_params",
        "target",
        "n_ops",
        "source",
    )

    def warm_state(self) -> dict:
        """What :meth:`restore` needs to call this loop's kernel in another process without
        tracing (the kernel's source, its packing of carry, logs and parameters): plain values and
        treedefs, picklable (:mod:`vtolpc.engines.warm`)."""
        return {name: getattr(self, name) for name in self._STATE}

    @classmethod
    def restore(cls, state: dict, carry) -> NativeLoop | None:
        """The loop of :meth:`warm_state` for an example ``carry`` of one vehicle, its kernel loaded
        from the kernel cache (or built again from the source); ``None`` when ``state`` does not
        fit (another carry layout, or this machine builds kernels of another target)."""
        ok, why = native_available()
        if not ok:
            raise NativeUnsupported(why)
        self = cls.__new__(cls)
        self.extras = {}
        try:
            for name in cls._STATE:
                setattr(self, name, state[name])
            leaves, self.treedef = jax.tree_util.tree_flatten(carry)
            fits = [(tuple(np.shape(a)), np.asarray(a).dtype) for a in leaves] == [
                (tuple(shape), np.dtype(dtype)) for shape, dtype, _ in self.layout
            ]
        except (KeyError, TypeError, ValueError):
            return None
        if not fits or self.target != kernel_target(self.float_dtype):
            return None
        self._load()
        return self

    def _load(self) -> None:
        """Load (or build) the kernel of ``self.source`` and bind its entry point."""
        self._slots = _slots(scalar_kinds(self.layout))
        self._log_slots = _slots(scalar_kinds(self.log_layout))
        self.lanes = self.target["lanes"]
        self.isa = self.target["isa"]
        self.mvec = bool(self.target["mvec"])
        self._lib, self.path = load_kernel(self.source, self.target)
        fn = self._lib.vtolpc_run
        fn.restype = None
        fn.argtypes = [
            ctypes.c_void_p,
            ctypes.c_void_p,
            ctypes.c_long,
            ctypes.c_long,
            ctypes.c_long,
            ctypes.c_long,
            ctypes.c_void_p,
            ctypes.c_void_p,
            ctypes.c_void_p,
        ]
        self._fn = fn
        self._int = np.int32 if self.float_dtype == np.float32 else np.int64

    def __call__(self, carry, n_iter: int, *, threads: int = 1, params=None):
        """Apply the body ``n_iter`` times to every vehicle of a batched ``carry`` (leading axis).

        ``params``: the parameters (for a loop built with ``params``), any values with the
        structure and zero pattern of those it was built with. Returns the new carry, and with
        ``logged=True`` also the logs, each leaf of shape ``(B, n_iter) + shape`` (as ``vmap`` of
        a ``lax.scan`` stacks them).
        """
        if self.has_params:
            if params is None or structure_key(params, self.float_dtype) != self.param_key:
                raise ValueError("this native loop was built for parameters of another structure or zero pattern")
            P = param_vector(params, self.float_dtype)
        else:
            P = np.zeros(1, self.float_dtype)
        assert P.size >= self.n_params
        leaves = [np.asarray(a) for a in jax.tree_util.tree_leaves(carry)]
        B = leaves[0].shape[0]
        L = self.lanes
        Bp = max(L, -(-B // L) * L)
        slots = self._slots
        nf = sum(k == "f" for k, _ in slots)
        fs = np.empty((max(nf, 1), Bp), self.float_dtype)
        iis = np.empty((max(len(slots) - nf, 1), Bp), self._int)
        pad = np.minimum(np.arange(Bp), B - 1)  # padded lanes repeat the last vehicle
        for a, (_shape, _dtype, start) in zip(leaves, self.layout):
            cols = a.reshape(B, -1)[pad]
            for j in range(cols.shape[1]):
                kind, s = slots[start + j]
                (fs if kind == "f" else iis)[s] = cols[:, j]
        log_slots = self._log_slots
        nlf = sum(k == "f" for k, _ in log_slots)
        n_iter = int(n_iter)
        flog = np.empty((n_iter, max(nlf, 1), Bp) if self.logged else (1, 1, 1), self.float_dtype)
        ilog = np.empty((n_iter, max(len(log_slots) - nlf, 1), Bp) if self.logged else (1, 1, 1), self._int)
        nb = Bp // L
        threads = max(1, min(int(threads), nb))
        edges = np.linspace(0, nb, threads + 1).astype(int)
        calls = [
            (
                fs.ctypes.data,
                iis.ctypes.data,
                Bp,
                int(edges[i]),
                int(edges[i + 1]),
                n_iter,
                flog.ctypes.data,
                ilog.ctypes.data,
                P.ctypes.data,
            )
            for i in range(threads)
        ]
        if threads == 1:
            self._fn(*calls[0])
        else:
            ts = [threading.Thread(target=self._fn, args=c) for c in calls]
            for t in ts:
                t.start()
            for t in ts:
                t.join()
        out = jax.tree_util.tree_unflatten(self.treedef, _unpack(self.layout, slots, (fs, iis), B, ()))
        if not self.logged:
            return out
        logs = _unpack(self.log_layout, log_slots, (flog, ilog), B, (n_iter,))
        return out, jax.tree_util.tree_unflatten(self.log_treedef, logs)


def packed_call(loop: NativeLoop, params=None):
    """A fast ``f(column) -> column`` over one iteration of ``loop`` for **one** vehicle whose carry
    is all floats: the first ``len(column)`` scalars of the carry in (in leaf order; the rest keep
    what the last call left), the new carry's scalars out.

    For calling a compiled feedback from Python (:func:`vtolpc.compile_feedback`): the buffers
    are allocated once, so a call is a copy in, the kernel, a copy out (microseconds). Calls are
    serialised by a lock (the buffers are shared).
    """
    kinds = scalar_kinds(loop.layout)
    if any(k != "f" for k in kinds) or loop.logged:
        raise NativeUnsupported("packed_call needs an all-float carry and no logs")
    if loop.has_params and structure_key(params, loop.float_dtype) != loop.param_key:
        raise ValueError("this native loop was built for parameters of another structure or zero pattern")
    L = loop.lanes
    fs = np.zeros((len(kinds), L), loop.float_dtype)
    spare = np.zeros((1, 1, 1), loop._int)
    flog = np.zeros((1, 1, 1), loop.float_dtype)
    P = param_vector(params, loop.float_dtype) if loop.has_params else np.zeros(1, loop.float_dtype)
    args = (fs.ctypes.data, spare.ctypes.data, L, 0, 1, 1, flog.ctypes.data, spare.ctypes.data, P.ctypes.data)
    fn, lock = loop._fn, threading.Lock()

    def call(column):
        with lock:
            column = np.asarray(column, loop.float_dtype)
            fs[: column.size] = column[:, None]
            fn(*args)
            return fs[:, 0].copy()

    call.buffers = (fs, spare, flog, P)  # type: ignore[attr-defined]  # alive as long as the callable
    return call


def structure_key(params, float_dtype):
    """What a kernel built for ``params`` depends on: the pytree structure, each leaf's shape and
    dtype, where its floats of the loop's type are exactly zero (folded), and the values of its
    other leaves (integers, booleans, floats of another type: folded); not the other float
    values, which the kernel reads at run time."""
    leaves, treedef = jax.tree_util.tree_flatten(params)
    parts = [str(treedef)]
    for a in leaves:
        a = np.asarray(a)
        if a.dtype == np.dtype(float_dtype):
            parts.append((a.shape, a.dtype.str, np.packbits(a.reshape(-1) == 0).tobytes()))
        else:
            parts.append((a.shape, a.dtype.str, a.tobytes()))
    return tuple(parts)


def param_vector(params, float_dtype):
    """The run-time parameters ``p0, p1, ...`` of :func:`scalarize`: the non-zero floats of the
    leaves, in order."""
    vals = [
        np.asarray(a).reshape(-1)
        for a in jax.tree_util.tree_leaves(params)
        if np.asarray(a).dtype == np.dtype(float_dtype)
    ]
    flat = np.concatenate(vals) if vals else np.zeros(0, float_dtype)
    flat = flat[flat != 0]
    return np.ascontiguousarray(flat if flat.size else np.zeros(1, float_dtype))


def _slots(kinds):
    """``(kind, row)`` of each scalar: floats and integers (and masks) numbered separately."""
    out, nf, ni = [], 0, 0
    for k in kinds:
        if k == "f":
            out.append(("f", nf))
            nf += 1
        else:
            out.append(("i", ni))
            ni += 1
    return out


def _unpack(layout, slots, buffers, B, lead):
    """Leaves of shape ``(B,) + lead + shape`` from the rows of the kernel's buffers (``lead``:
    the iteration axis of the logs, which comes first in the buffers)."""
    fbuf, ibuf = buffers
    leaves = []
    for shape, dtype, start in layout:
        size = int(np.prod(shape))
        cols = np.empty((B,) + lead + (size,), dtype)
        for j in range(size):
            kind, s = slots[start + j]
            rows = (fbuf if kind == "f" else ibuf)[..., s, :B]  # lead + (B,)
            cols[..., j] = np.moveaxis(rows, -1, 0)
        leaves.append(cols.reshape((B,) + lead + shape))
    return leaves


# ---------------------------------------------------------------------------------------------
# One compiled loop per controller and settings, shared by calls and threads
# ---------------------------------------------------------------------------------------------
_LOOPS: dict = {}  # key -> (NativeLoop or the NativeUnsupported it raised, objects the key's ids name)
_LOOPS_LOCK = threading.Lock()
_KEY_LOCKS: dict = {}
_LOOP_CACHE_SIZE = 16


def _unwrap(loop):
    if isinstance(loop, Exception):
        raise loop
    return loop


def cached_loop(key, keep, build):
    """The loop ``build()`` makes for ``key``, built once (also when threads ask at once).

    ``key`` may hold ``id()`` of objects: ``keep`` (those objects) is stored with the entry so the
    ids cannot be reused while it lives. A :class:`NativeUnsupported` from ``build`` is cached
    too, so the next chunk of a run does not trace the body again only to fail again. The
    selected ISA (:func:`~vtolpc.engines.toolchain.selected_isa`) is part of the key.
    """
    key = (selected_isa(), key)
    with _LOOPS_LOCK:
        hit = _LOOPS.get(key)
        if hit is not None:
            return _unwrap(hit[0])
        lock = _KEY_LOCKS.setdefault(key, threading.Lock())
    with lock:
        with _LOOPS_LOCK:
            hit = _LOOPS.get(key)
        if hit is not None:
            return _unwrap(hit[0])
        try:
            loop = build()
        except NativeUnsupported as e:
            loop = e
        with _LOOPS_LOCK:
            while len(_LOOPS) >= _LOOP_CACHE_SIZE:
                _LOOPS.pop(next(iter(_LOOPS)))
            _LOOPS[key] = (loop, keep)
            _KEY_LOCKS.pop(key, None)
    return _unwrap(loop)


def clear_loop_cache() -> None:
    """Forget the compiled loops of this process (the disk cache stays)."""
    with _LOOPS_LOCK:
        _LOOPS.clear()
