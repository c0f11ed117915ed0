"""The warm start of the native engine: a persistent map from a loop's *structure* to its built kernel.

Building a native loop (:class:`~vtolpc.engines.native.NativeLoop`) traces the loop body to a
jaxpr and scalarises it, about a second of a short run, in every process, even when the kernel
itself is found in the kernel cache. This module keeps, beside the kernels, what a later process
needs to call the kernel without tracing: the kernel's source (its cache name) and calling
metadata (the packing of the carry, the logs and the parameters), and any compiled XLA
executables the caller attaches (the final sample of :func:`vtolpc.simulate`, :func:`warm_call`), under a
**structure key** (:func:`structure_digest`), a SHA-256 of everything the traced program
depends on apart from the run-time values:

* the pytree structure of the parameters and of the carry (the ``jax.tree_util`` treedef with
  every static field, the shapes and dtypes of the leaves, where the float parameters are exactly
  zero, the values of the non-float ones: :func:`vtolpc.engines.native.structure_key`), the
  caller's key (the loop's shape) and the float type;
* the **source** of every class in those pytrees and of their bases, and of the functions and
  classes held in static fields: the bytes of the file each is defined in
  (:func:`inspect.getsourcefile`), and the bytes of every ``.py`` file of vtolpc itself;
* the versions of Python, NumPy, JAX and jaxlib (and of the package of each class found),
  ``XLA_FLAGS``, the selected instruction set and the CPU's feature flags.

When any class's source cannot be found (a class typed into a REPL), or a source file was
modified after this process started (the code running may not be the code on disk), or a static
field holds an object without a stable description, there is no key and the loop is traced as
before. An entry is a pickle ``warm/<key>.pkl`` with its SHA-256 record ``warm/<key>.sha256`` in
the native cache directory (:func:`vtolpc.cache.native_cache_dir`), each written atomically and
held to the kernel cache's standard (a private directory of this user): an entry whose record does
not match, or that cannot be read, is ignored and rebuilt. This module imports nothing of the
domain.
"""

from __future__ import annotations

import hashlib
import inspect
import os
import pickle
import platform
import sys
import time
import types
import warnings
from pathlib import Path

import jax
import numpy as np

from vtolpc.cache import compilation_cache_disabled
from vtolpc.engines import kernel_cache
from vtolpc.engines.native import NativeLoop
from vtolpc.engines.toolchain import (
    CompilerWarning,
    _cache_root,
    _cpu_signature,
    _replace_atomically,
    adopt_probes,
    check_private,
    probe_record,
    selected_isa,
)

__all__ = [
    "FORMAT",
    "DISABLE_ENV",
    "MAX_ENTRIES",
    "structure_digest",
    "entry_path",
    "load_entry",
    "store_entry",
    "warm_loop",
    "warm_call",
]

FORMAT = 1
MAX_ENTRIES = 64  # entries kept in ``warm/``, the least recently used removed first
DISABLE_ENV = "VTOLPC_NATIVE_WARM"
_PACKAGE = Path(__file__).resolve().parents[1]  # the vtolpc package directory
_file_digests: dict = {}
_package_digest: list = []
_last_refusal: list = []  # why the last key could not be formed (for tests and debugging)


class _Opaque(Exception):
    """Part of the structure has no stable, process-independent description."""


def _process_start() -> float:
    """When this process started (epoch seconds; Linux ``/proc``, else when this module was imported)."""
    try:
        with open("/proc/self/stat") as f:
            ticks = int(f.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/stat") as f:
            boot = next(float(line.split()[1]) for line in f if line.startswith("btime"))
        return boot + ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, StopIteration):
        return _IMPORTED


_IMPORTED = time.time()
_STARTED = _process_start()


def _file_digest(path: str) -> str:
    """SHA-256 of the file at ``path``, read once per process; :class:`_Opaque` when it changed
    after the process started (the code running may not be the code on disk) or cannot be read."""
    hit = _file_digests.get(path)
    if hit is None:
        try:
            with open(path, "rb") as f:
                if os.fstat(f.fileno()).st_mtime > _STARTED:
                    raise _Opaque(f"{path} was modified after this process started")
                hit = hashlib.sha256(f.read()).hexdigest()
        except OSError as e:
            raise _Opaque(f"{path}: {e}") from None
        _file_digests[path] = hit
    return hit


def _package_files_digest() -> str:
    """SHA-256 over every ``.py`` file of the vtolpc package (its path and bytes)."""
    if not _package_digest:
        h = hashlib.sha256()
        for path in sorted(_PACKAGE.rglob("*.py")):
            h.update(str(path.relative_to(_PACKAGE)).encode() + b"\0" + _file_digest(str(path)).encode())
        _package_digest.append(h.hexdigest())
    return _package_digest[0]


def _source_of(obj) -> str:
    """``module.qualname@sha256(file)`` of a class or function; :class:`_Opaque` without a file."""
    try:
        path = inspect.getsourcefile(obj)
    except TypeError:
        path = None
    if not path:
        raise _Opaque(f"the source of {obj!r} cannot be found")
    return f"{obj.__module__}.{obj.__qualname__}@{_file_digest(path)}"


def _class_sources(cls: type, out: set) -> None:
    for c in cls.__mro__:
        if c.__module__ != "builtins":
            out.add(_source_of(c))
            version = getattr(sys.modules.get(c.__module__.split(".")[0]), "__version__", None)
            out.add(f"{c.__module__.split('.')[0]}=={version}")


def _describe(obj, sources: set) -> str:
    """A process-independent description of a static value, adding the sources it depends on."""
    if obj is None or isinstance(obj, (bool, int, float, complex, str, bytes)):
        return repr(obj)
    if isinstance(obj, (tuple, list)):
        return f"{type(obj).__name__}({','.join(_describe(a, sources) for a in obj)})"
    if isinstance(obj, dict):
        return "dict(" + ",".join(f"{_describe(k, sources)}:{_describe(v, sources)}" for k, v in obj.items()) + ")"
    if isinstance(obj, (frozenset, set)):
        return f"{type(obj).__name__}({','.join(sorted(_describe(a, sources) for a in obj))})"
    if isinstance(obj, (np.ndarray, np.generic)):
        a = np.asarray(obj)
        return f"array({a.dtype.str},{a.shape},{hashlib.sha256(a.tobytes()).hexdigest()})"
    if isinstance(obj, type):
        _class_sources(obj, sources)
        return f"class {obj.__module__}.{obj.__qualname__}"
    if isinstance(obj, (types.FunctionType, types.MethodType)):
        sources.add(_source_of(inspect.unwrap(obj)))
        return f"function {obj.__module__}.{obj.__qualname__}"
    text = repr(obj)
    if " at 0x" in text:
        raise _Opaque(f"{text} has no stable description")
    _class_sources(type(obj), sources)
    return f"{type(obj).__module__}.{type(obj).__qualname__}:{text}"


def _dtype(leaf) -> np.dtype:
    return np.dtype(leaf.dtype) if hasattr(leaf, "dtype") else np.result_type(leaf)


def _walk(treedef, sources: set) -> None:
    """Add the classes of every node of ``treedef`` and the sources its static data depends on."""
    data = treedef.node_data()
    if data is None:
        return
    node_type, aux = data
    _class_sources(node_type, sources)
    _describe(aux, sources)
    for child in treedef.children():
        _walk(child, sources)


def structure_digest(trees, key, float_dtype) -> str | None:
    """The structure key of a loop over the pytrees ``trees`` (its parameters and carry), or ``None``
    when it cannot be formed safely (see the module docstring) or ``$VTOLPC_NATIVE_WARM`` is ``0``.

    Parameters
    ----------
    trees : sequence of pytrees
        What shapes the traced program apart from the code: the parameters (as
        :func:`~vtolpc.engines.native.structure_key` describes them: pass that key as part of
        ``key``) and an example carry (shapes and dtypes).
    key : object
        The caller's description of the rest (the loop's shape, the parameters' structure key);
        hashed through its ``repr``, which must not hold memory addresses.
    float_dtype : the loop's float type.
    """
    if os.environ.get(DISABLE_ENV, "").strip().lower() in ("0", "off", "no", "false"):
        return None
    sources: set = set()
    try:
        shapes = []
        for tree in trees:
            leaves, treedef = jax.tree_util.tree_flatten(tree)
            _walk(treedef, sources)
            shapes.append((str(treedef), [(np.shape(a), _dtype(a).str) for a in leaves]))
        text = repr(key)
        if " at 0x" in text:
            raise _Opaque("the key holds a memory address")
        parts = [
            f"format {FORMAT}",
            platform.python_version(),
            f"numpy {np.__version__}",
            f"jax {jax.__version__}",
            f"jaxlib {sys.modules['jaxlib'].__version__}",
            os.environ.get("XLA_FLAGS", ""),
            selected_isa(),
            _cpu_signature(),
            np.dtype(float_dtype).str,
            _package_files_digest(),
            repr(shapes),
            text,
            *sorted(sources),
        ]
    except _Opaque as why:
        _last_refusal[:] = [str(why)]
        return None
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:32]


def _warm_dir() -> Path:
    """``warm/`` in the kernel cache directory, created 0700 and checked private."""
    path = _cache_root() / "warm"
    path.mkdir(mode=0o700, exist_ok=True)
    return check_private(path)


def entry_path(digest: str) -> Path:
    """The file of the entry ``digest`` (its record: the same name with ``.sha256``)."""
    return _warm_dir() / f"{digest}.pkl"


def load_entry(digest: str) -> dict | None:
    """The entry stored under ``digest`` (a dict), or ``None``: none stored, unreadable, or not
    matching its SHA-256 record (then with a :class:`CompilerWarning`; the caller rebuilds it)."""
    try:
        path = entry_path(digest)
        recorded = path.with_suffix(".sha256").read_text().strip()
        data = path.read_bytes()
    except OSError:
        return None
    if hashlib.sha256(data).hexdigest() != recorded:
        warnings.warn(
            f"the native warm-start entry {path} does not match its SHA-256 record: rebuilding it",
            CompilerWarning,
            stacklevel=3,
        )
        return None
    try:
        entry = pickle.loads(data)
    except Exception:  # an entry of another version of a class: rebuild
        return None
    if not isinstance(entry, dict) or entry.get("format") != FORMAT or entry.get("digest") != digest:
        return None
    kernel_cache.touch(path)
    return entry


def store_entry(digest: str, entry: dict) -> bool:
    """Store ``entry`` under ``digest`` (atomically, the record last); ``False`` when it cannot be
    pickled or written (the warm start is an optimisation, never a reason to fail)."""
    try:
        data = pickle.dumps({**entry, "format": FORMAT, "digest": digest}, protocol=pickle.HIGHEST_PROTOCOL)
        path = entry_path(digest)
        _replace_atomically(path, lambda tmp: tmp.write_bytes(data))
        digest_text = hashlib.sha256(data).hexdigest() + "\n"
        _replace_atomically(path.with_suffix(".sha256"), lambda tmp: tmp.write_text(digest_text))
        _evict(path.parent, keep=path)
    except (OSError, pickle.PicklingError, TypeError, AttributeError):
        return False
    return True


def _evict(directory: Path, keep: Path) -> None:
    """Hold ``directory`` to :data:`MAX_ENTRIES` entries, removing the least recently used (the
    modification time, renewed at every load) with their records."""
    found = []
    for path in directory.glob("*.pkl"):
        try:
            found.append((path.stat().st_mtime, path.name, path))
        except OSError:
            continue
    found.sort()
    for _, _, path in found[: max(0, len(found) - MAX_ENTRIES)]:
        if path != keep:
            path.unlink(missing_ok=True)
            path.with_suffix(".sha256").unlink(missing_ok=True)


def _serialize(compiled):
    from jax.experimental.serialize_executable import serialize

    return serialize(compiled)


def _deserialize(blob):
    from jax.experimental.serialize_executable import deserialize_and_load

    payload, in_tree, out_tree = blob
    return deserialize_and_load(payload, in_tree, out_tree)


def warm_loop(body, carry, float_dtype, *, key, params=None, logged=False) -> NativeLoop:
    """``NativeLoop(body, carry, float_dtype, logged=logged, params=params)``, restored without
    tracing from the entry of its structure key when there is one, else built and stored.

    Parameters
    ----------
    body, carry, float_dtype, params, logged
        As :class:`~vtolpc.engines.native.NativeLoop`. ``body`` must be vtolpc's code (covered by
        the package's source digest) or be named in ``key`` by a class of the parameters.
    key : object
        What else shapes the trace (see :func:`structure_digest`): at least the parameters'
        :func:`~vtolpc.engines.native.structure_key` and the loop's shape.

    Returns
    -------
    NativeLoop
        With ``warm_digest``, its structure key (``None``: no warm start), for :func:`warm_call`.
    """
    digest = structure_digest((params, carry), key, float_dtype)
    entry = load_entry(digest) if digest else None
    if entry is not None:
        adopt_probes(entry.get("toolchain"))  # the compiler need not run again to name the kernel
        loop = NativeLoop.restore(entry.get("loop", {}), carry)
        if loop is not None:
            loop.warm_digest = digest
            return loop
    loop = NativeLoop(body, carry, float_dtype, logged=logged, params=params)
    if digest is not None and store_entry(digest, {"loop": loop.warm_state(), "toolchain": probe_record()}):
        loop.warm_digest = digest
    return loop


def warm_call(loop: NativeLoop, name: str, build, args):
    """Call a compiled XLA executable that belongs to ``loop`` (its final step, say) on ``args``,
    the executable kept with the loop; the outputs as NumPy arrays.

    ``build()`` returns the executable (``jax.jit(f).lower(*args).compile()``); it is called once
    per process and, for a loop of :func:`warm_loop`, once per structure key: a later process
    loads the executable from the entry ``<key>-<name>`` instead of tracing and compiling it
    (``name`` must say what else the executable depends on, e.g. the shapes of its arguments).

    An executable that XLA loaded from JAX's persistent compilation cache cannot be serialised
    again (the payload lacks its functions), so ``build`` runs with that cache off; the
    serialised executable is loaded back and must give bit-identical outputs on ``args`` before
    it is stored, and a stored one that fails to load or run is built again.
    """
    fn = loop.extras.get(name)
    if fn is not None:
        return jax.device_get(fn(*args))
    digest = loop.warm_digest
    entry = load_entry(f"{digest}-{name}") if digest else None
    if entry is not None:
        try:
            fn = _deserialize(entry["executable"])
            out = jax.device_get(fn(*args))
        except Exception:  # an executable this jaxlib cannot load or run: build it again
            pass
        else:
            loop.extras[name] = fn
            return out
    with compilation_cache_disabled():
        fn = build()
    out = jax.device_get(fn(*args))
    loop.extras[name] = fn
    if digest is not None:
        _store_executable(f"{digest}-{name}", fn, args, out)
    return out


def _store_executable(name: str, fn, args, out) -> None:
    """Store ``fn`` under ``name`` if its serialised form loads back and reproduces ``out`` bit for bit."""
    try:
        blob = _serialize(fn)
        again = jax.device_get(_deserialize(blob)(*args))
    except Exception:  # an executable that cannot be serialised: no warm start for it
        return
    same = jax.tree_util.tree_structure(again) == jax.tree_util.tree_structure(out) and all(
        np.array_equal(a, b, equal_nan=True)
        for a, b in zip(jax.tree_util.tree_leaves(again), jax.tree_util.tree_leaves(out))
    )
    if same:
        store_entry(name, {"executable": blob})
