"""JAX's random-number primitives as the integer programs XLA runs for them.

A loop body that draws ``jax.random.uniform``, ``normal`` or ``bits`` from ``fold_in`` keys holds
its keys as ``key<fry>`` values (``random_wrap``), derives keys (``random_fold_in``,
``random_split``, ``random_seed``) and draws bits (``random_bits``); all of these end in the
Threefry-2x32 hash (``threefry2x32``: twenty rounds of 32-bit addition, rotation and exclusive
or, Salmon et al. 2011). :func:`expansion` traces JAX's own implementation of each one (the
functions XLA compiles, with the hash unrolled as on the GPU, which computes the same bits as the
CPU's rolled loop) into a jaxpr of ``uint32`` operations, which the scalariser then evaluates like
any other jaxpr. The one exception is the hash of a variable: the scalariser calls the kernel's
``v_threefry`` instead (:meth:`~vtolpc.engines.scalarise._Scalarizer.threefry`), the same rounds
on native 32-bit vector lanes, where the expansion would hold each word in the loop's integer
lanes and mask every sum back to 32 bits (in a float64 loop, 64-bit lanes: half the words per
register and three times the instructions). The streams are JAX's bit for bit either way.

A key is held as its *physical* array: ``uint32`` of shape ``aval.shape + key_shape``
(:func:`physical_shape`); ``random_wrap`` and ``random_unwrap`` are the identity on it.
"""

from __future__ import annotations

import functools

import jax
import numpy as np
from jax._src import prng  # JAX's key implementations (the functions its lowering runs)

from vtolpc.engines.errors import NativeUnsupported

__all__ = ["IDENTITY", "PRIMITIVES", "expansion", "is_key", "physical_shape"]

IDENTITY = ("random_wrap", "random_unwrap")
PRIMITIVES = (
    *IDENTITY,
    *("random_fold_in", "random_split", "random_bits", "random_seed", "threefry2x32", "iota_2x32_shape"),
)


def is_key(dtype) -> bool:
    """Whether ``dtype`` is a typed PRNG key (``key<fry>``)."""
    return jax.dtypes.issubdtype(dtype, jax.dtypes.prng_key)


def physical_shape(aval) -> tuple:
    """The shape of the array that holds ``aval``: its own, or for keys its shape then the key's."""
    if is_key(aval.dtype):
        return tuple(aval.shape) + tuple(aval.dtype._impl.key_shape)
    return tuple(aval.shape)


def _physical_aval(aval):
    dtype = np.dtype("uint32") if is_key(aval.dtype) else aval.dtype
    return jax.ShapeDtypeStruct(physical_shape(aval), dtype)


def _impl_of(eqn):
    for v in (*eqn.invars, *eqn.outvars):
        if is_key(v.aval.dtype):
            return v.aval.dtype._impl
    return eqn.params.get("impl")


def expansion(eqn):
    """The closed jaxpr on physical arrays that computes the random primitive ``eqn``'s outputs
    (``None`` for ``random_wrap``/``random_unwrap``, the identity). ``NativeUnsupported`` for a
    key implementation other than Threefry."""
    name = eqn.primitive.name
    if name in IDENTITY:
        return None
    impl = _impl_of(eqn)
    if name not in ("threefry2x32", "iota_2x32_shape") and impl is not prng.threefry_prng_impl:
        raise NativeUnsupported(f"{name} of the {getattr(impl, 'name', impl)} key implementation (only threefry2x32)")
    params = tuple(sorted((k, v) for k, v in eqn.params.items() if k != "impl"))
    avals = tuple(_physical_aval(v.aval) for v in eqn.invars)
    key_ndims = tuple(len(v.aval.shape) if is_key(v.aval.dtype) else None for v in eqn.invars)
    return _traced(name, params, avals, key_ndims)


@functools.lru_cache(maxsize=64)
def _traced(name, params, avals, key_ndims):
    prm = dict(params)
    impl = prng.threefry_prng_impl
    ndim = key_ndims[0] if key_ndims else None  # the first input's key dimensions
    if name == "threefry2x32":
        fn = functools.partial(prng._threefry2x32_lowering, use_rolled_loops=False)
    elif name == "iota_2x32_shape":  # the row-major index of each element as (high, low) 32-bit words
        index = np.arange(int(np.prod(prm["shape"])), dtype=np.uint64).reshape(prm["shape"])
        words = ((index >> np.uint64(32)).astype(np.uint32), (index & np.uint64(0xFFFFFFFF)).astype(np.uint32))

        def fn():
            return tuple(jax.numpy.asarray(w) for w in words)
    elif name == "random_fold_in":

        def fn(keys, msgs):
            return prng.random_fold_in_impl_base(impl, keys, msgs, avals[0].shape[:ndim])
    elif name == "random_split":

        def fn(keys):
            return prng.random_split_impl_base(impl, keys, ndim, shape=prm["shape"])
    elif name == "random_bits":

        def fn(keys):
            return prng.random_bits_impl_base(impl, keys, ndim, bit_width=prm["bit_width"], shape=prm["shape"])
    else:  # random_seed

        def fn(seeds):
            return prng.random_seed_impl_base(seeds, impl=impl)

    return jax.make_jaxpr(fn)(*avals)
