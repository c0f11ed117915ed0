"""A C99 export (:func:`vtolpc.deploy.c_export.export_c`) compiled and called from Python.

For checking an export against JAX and in the loop, and for timing it: the export is compiled
with the strict flags a flight stack would use (:data:`STRICT_FLAGS`) into a shared library,
with a small driver that runs the step over a batch of inputs and times it with
``clock_gettime`` over many calls (:meth:`CompiledExport.time_ns`: the C time of one call, no
Python or ctypes overhead). Every struct of the export holds only its float type, so a struct
is a row of a NumPy array (the driver checks the sizes).

:class:`EmulatedExport` runs the same test vectors on another instruction set: the export is
cross-compiled into a static executable (by default for 32-bit ARM with its hardware floating
point, ``arm-linux-gnueabihf-gcc``) that reads the parameters and input rows on its standard
input and writes the output rows, run under QEMU's user-mode emulation (``qemu-arm``).
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from vtolpc.deploy.c_export import CExport

__all__ = ["STRICT_FLAGS", "CompiledExport", "EmulatedExport", "c_compiler"]

STRICT_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2")

_DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <time.h>
#include "@P@.h"

long @P@_sizes(int which) {
  return which == 0 ? (long)sizeof(@P@_params) : which == 1 ? (long)sizeof(@P@_input) : (long)sizeof(@P@_output);
}

void @P@_batch(const @P@_params *p, const @P@_input *in, @P@_output *out, int *rc, long n) {
  long i;
  for (i = 0; i < n; ++i) rc[i] = @P@_step(p, in + i, out + i);
}

/* the median over `repeats` of the mean time of `calls` calls (ns); the inputs cycle over n */
double @P@_time_ns(const @P@_params *p, const @P@_input *in, @P@_output *out, long n, long calls, int repeats) {
  double best[64];
  int r, a, b;
  long i;
  volatile int sink = 0;
  if (repeats > 64) repeats = 64;
  for (r = 0; r < repeats; ++r) {
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (i = 0; i < calls; ++i) sink += @P@_step(p, in + i % n, out);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    best[r] = ((double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec)) / (double)calls;
  }
  for (a = 1; a < repeats; ++a)
    for (b = a; b > 0 && best[b - 1] > best[b]; --b) { double t = best[b]; best[b] = best[b - 1]; best[b - 1] = t; }
  (void)sink;
  return best[repeats / 2];
}
"""

_STREAM_DRIVER = r"""
#include <stdio.h>
#include "@P@.h"

/* stdin: one @P@_params, then input rows to the end; stdout: per row its @P@_output, then one
   int per row (the return codes). "sizes" as the argument prints the three struct sizes. */
int main(int argc, char **argv) {
  static @P@_params p;
  static @P@_input in;
  static @P@_output out;
  static int rc[@MAX@];
  long n = 0, i;
  (void)argv;
  if (argc > 1) {
    printf("%ld %ld %ld\n", (long)sizeof(@P@_params), (long)sizeof(@P@_input), (long)sizeof(@P@_output));
    return 0;
  }
  if (fread(&p, sizeof p, 1, stdin) != 1) return 2;
  while (n < @MAX@ && fread(&in, sizeof in, 1, stdin) == 1) {
    rc[n++] = @P@_step(&p, &in, &out);
    if (fwrite(&out, sizeof out, 1, stdout) != 1) return 2;
  }
  for (i = 0; i < n; ++i)
    if (fwrite(rc + i, sizeof rc[i], 1, stdout) != 1) return 2;
  return 0;
}
"""


def c_compiler() -> str | None:
    """The C compiler: ``$CC``, else ``cc``, ``gcc`` or ``clang`` on the ``PATH`` (``None`` if none)."""
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return name
    return None


class _ExportRows:
    """The row layout of an export's structs: parameters, inputs and outputs as arrays of its float type."""

    def __init__(self, export: CExport):
        self.export = export
        self.dtype = np.dtype(export.precision)
        self.n_params = sum(f.size for f in export.params)
        self.n_in = sum(f.size for f in export.inputs)
        self.n_out = sum(f.size for f in export.outputs)
        self.default_params = np.concatenate([np.asarray(f.default, self.dtype) for f in export.params])

    def _check_sizes(self, sizes) -> None:
        item = self.dtype.itemsize
        if list(sizes) != [self.n_params * item, self.n_in * item, self.n_out * item]:
            raise RuntimeError("the compiler padded a struct of the export: it cannot be read as an array")

    def _params(self, params) -> np.ndarray:
        return np.ascontiguousarray(self.default_params if params is None else params, self.dtype)

    def _fields(self, out: np.ndarray) -> dict[str, np.ndarray]:
        n, fields, start = out.shape[0], {}, 0
        for f in self.export.outputs:
            fields[f.name] = out[:, start : start + f.size].reshape((n,) + f.shape)
            start += f.size
        return fields

    def pack(self, x, v, R, w, z=None) -> np.ndarray:
        """Input rows ``(N, n_in)`` from batches of states (``x (N, 3)``, ``R (N, 3, 3)``, ...)."""
        x = np.atleast_2d(x)
        n = x.shape[0]
        parts = [x, np.reshape(v, (n, 3)), np.reshape(R, (n, 9)), np.reshape(w, (n, 3))]
        if z is not None and np.size(z):
            parts.append(np.reshape(z, (n, -1)))
        rows = np.ascontiguousarray(np.concatenate(parts, axis=1), self.dtype)
        if rows.shape[1] != self.n_in:
            raise ValueError(f"inputs have {rows.shape[1]} values per row, the export takes {self.n_in}")
        return rows


class CompiledExport(_ExportRows):
    """An export compiled with :data:`STRICT_FLAGS` into a shared library and loaded with ctypes.

    Parameters
    ----------
    export : CExport
    directory : path, optional
        Where to build (a fresh temporary directory by default, removed with the object).
    flags : sequence of str
        Compiler flags (default :data:`STRICT_FLAGS`); ``-fPIC -shared`` are added.

    Raises
    ------
    RuntimeError
        No C compiler, or the compiler rejects the source (its message).
    """

    def __init__(self, export: CExport, directory=None, *, flags=STRICT_FLAGS):
        cc = c_compiler()
        if cc is None:
            raise RuntimeError("no C compiler found: set CC or install cc, gcc or clang")
        self.export = export
        self._tmp = tempfile.TemporaryDirectory(prefix="vtolpc-export-") if directory is None else None
        d = Path(self._tmp.name if self._tmp is not None else directory)
        export.write(d)
        P = export.prefix
        (d / f"{P}_driver.c").write_text(_DRIVER.replace("@P@", P))
        lib = d / f"lib{P}.so"
        cmd = [cc, *flags, "-fPIC", "-shared", "-o", str(lib), str(d / f"{P}.c"), str(d / f"{P}_driver.c"), "-lm"]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        if done.returncode != 0:
            raise RuntimeError(f"{cc} failed on the export: {done.stderr.strip()}")
        super().__init__(export)
        self.path = lib
        self._lib = ctypes.CDLL(str(lib))
        sizes = getattr(self._lib, f"{P}_sizes")
        sizes.restype = ctypes.c_long
        sizes.argtypes = [ctypes.c_int]
        self._check_sizes([sizes(0), sizes(1), sizes(2)])
        self._batch = getattr(self._lib, f"{P}_batch")
        self._batch.restype = None
        self._batch.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_long]
        self._time = getattr(self._lib, f"{P}_time_ns")
        self._time.restype = ctypes.c_double
        self._time.argtypes = [ctypes.c_void_p] * 3 + [ctypes.c_long, ctypes.c_long, ctypes.c_int]

    def __call__(self, rows, params=None) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """The step over input rows ``(N, n_in)``: the outputs by field name (each ``(N,) + shape``)
        and the return codes ``(N,)``."""
        rows = np.ascontiguousarray(np.atleast_2d(rows), self.dtype)
        P = self._params(params)
        n = rows.shape[0]
        out = np.zeros((n, self.n_out), self.dtype)
        rc = np.zeros(n, np.intc)
        self._batch(P.ctypes.data, rows.ctypes.data, out.ctypes.data, rc.ctypes.data, n)
        return self._fields(out), rc

    def time_ns(self, rows, *, calls: int = 20000, repeats: int = 9, params=None) -> float:
        """Median over ``repeats`` of the mean C time (ns) of one step over ``calls`` calls,
        cycling over the input ``rows`` (``clock_gettime`` in the driver: no Python overhead)."""
        rows = np.ascontiguousarray(np.atleast_2d(rows), self.dtype)
        P = self._params(params)
        out = np.zeros(self.n_out, self.dtype)
        return float(self._time(P.ctypes.data, rows.ctypes.data, out.ctypes.data, rows.shape[0], calls, repeats))


class EmulatedExport(_ExportRows):
    """An export cross-compiled into a static executable and run under QEMU user-mode emulation.

    The same calling convention as :class:`CompiledExport` (rows in, output fields and return
    codes out), on another instruction set: by default 32-bit ARM with hardware floating point
    (``arm-linux-gnueabihf-gcc``, Debian ``gcc-arm-linux-gnueabihf``, run by ``qemu-arm`` from
    ``qemu-user``), the floating-point unit of the Cortex-A class next to the Cortex-M4F build.

    Parameters
    ----------
    export : CExport
    directory : path, optional
        Where to build (a fresh temporary directory by default, removed with the object).
    cc, emulator : str
        The cross-compiler and the user-mode emulator.
    flags : sequence of str
        Compiler flags (default :data:`STRICT_FLAGS`); ``-static`` is added.
    max_rows : int
        The most rows one call runs (the driver's static buffer of return codes).

    Raises
    ------
    RuntimeError
        The cross-compiler or the emulator is missing (named, with the Debian packages), or the
        compiler rejects the source (its message).
    """

    def __init__(
        self,
        export: CExport,
        directory=None,
        *,
        cc: str = "arm-linux-gnueabihf-gcc",
        emulator: str = "qemu-arm",
        flags=STRICT_FLAGS,
        max_rows: int = 100_000,
    ):
        for tool, package in ((cc, "gcc-arm-linux-gnueabihf"), (emulator, "qemu-user")):
            if shutil.which(tool) is None:
                raise RuntimeError(f"{tool} not found: install it (Debian package {package})")
        super().__init__(export)
        self.max_rows = int(max_rows)
        self.emulator = emulator
        self._tmp = tempfile.TemporaryDirectory(prefix="vtolpc-export-") if directory is None else None
        d = Path(self._tmp.name if self._tmp is not None else directory)
        export.write(d)
        P = export.prefix
        driver = _STREAM_DRIVER.replace("@P@", P).replace("@MAX@", str(self.max_rows))
        (d / f"{P}_main.c").write_text(driver)
        self.path = d / f"{P}.{cc.split('-')[0]}"
        cmd = [cc, *flags, "-static", "-o", str(self.path), str(d / f"{P}.c"), str(d / f"{P}_main.c"), "-lm"]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        if done.returncode != 0:
            raise RuntimeError(f"{cc} failed on the export: {done.stderr.strip()}")
        sizes = self._run(["sizes"], b"").decode().split()
        self._check_sizes([int(x) for x in sizes])

    def _run(self, args, data: bytes) -> bytes:
        done = subprocess.run([self.emulator, str(self.path), *args], input=data, capture_output=True, timeout=600)
        if done.returncode != 0:
            raise RuntimeError(f"{self.path.name} under {self.emulator} exited with {done.returncode}")
        return done.stdout

    def __call__(self, rows, params=None) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """The step over input rows ``(N, n_in)``, on the emulated machine: the outputs by field
        name (each ``(N,) + shape``) and the return codes ``(N,)``."""
        rows = np.ascontiguousarray(np.atleast_2d(rows), self.dtype)
        n = rows.shape[0]
        if n > self.max_rows:
            raise ValueError(f"{n} rows in one call; this build takes at most {self.max_rows} (max_rows)")
        raw = self._run([], self._params(params).tobytes() + rows.tobytes())
        n_bytes = n * self.n_out * self.dtype.itemsize
        if len(raw) != n_bytes + n * np.dtype(np.int32).itemsize:
            raise RuntimeError(f"{self.path.name} wrote {len(raw)} bytes for {n} rows")
        out = np.frombuffer(raw[:n_bytes], self.dtype).reshape(n, self.n_out)
        return self._fields(out), np.frombuffer(raw[n_bytes:], np.int32).astype(np.intc)
