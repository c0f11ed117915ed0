"""Any controller exported as a dependency-free C99 function: ``<prefix>.h`` and ``<prefix>.c``.

The feedback (6) with its reference jet is traced by JAX and scalarised exactly as the native
engine does (:func:`vtolpc.engines.scalarise.scalarize`), then written as scalar C99
(:func:`vtolpc.engines.emit_c.emit_c`): nothing of the mathematics is written again. The
controller's float leaves (gains, nominal vehicle, target) are traced as inputs, so each becomes
a field of the ``<prefix>_params`` struct named from its pytree path (``pmpc.K1`` ->
``pmpc_K1``), tunable at run time; a default initialiser holds the controller's values.

``int <prefix>_step(const <prefix>_params *p, const <prefix>_input *in, <prefix>_output *out)``
takes the measured state ``(x, v, R, w)`` and the controller state ``z`` and returns the thrust
``u``, the torque ``tau``, the controller state at the next sample ``z_next`` and the diagnostics
``Td, Rr, wr, wr'``, exactly as the digital loop of :mod:`vtolpc.sim.loop` runs one sample: for a
hybrid controller the jump map first (``z -> jump(state, z)``: its logic and jump count), then
the feedback at the (jumped) state, then ``z_next = z + T_s z'`` on the flowing parts (forward
Euler; logic and jump count kept). ``z'`` is output in the layout of ``z`` (zero on the logic and
the jump count). It returns 0, or on a non-finite input (1), parameter (2) or result (3) a
non-zero code with every output set to zero.

The controller state is one flat array ``z[]`` whose layout, part by part
(:meth:`~vtolpc.control.state.ControllerState.layout`: the PMPC's integral state, the extraction
map's state, the goal's clock or path parameter, a hybrid law's logic and jump count, a
baseline's filters), the header writes out: a comment and an ``<PREFIX>_Z_<PART>`` offset and
``<PREFIX>_Z_<PART>_SIZE`` per part.
``<prefix>_rotation_from_quaternion`` turns a scalar-first unit quaternion into the ``R`` of the
input, traced from :func:`vtolpc.geometry.rotations.rotation_from_quaternion`.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import os
import re
import shutil
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from vtolpc.control.base import AbstractController
from vtolpc.engines.emit_c import c_types, emit_c
from vtolpc.engines.scalarise import scalarize
from vtolpc.geometry.rotations import rotation_from_quaternion
from vtolpc.model.vehicle import State
from vtolpc.validation import require_x64

__all__ = ["CExport", "CField", "PRECISIONS", "check_prefix", "export_c", "param_values"]

PRECISIONS = ("float64", "float32")
_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if inline int long "
    "register restrict return short signed sizeof static struct switch typedef union unsigned void volatile while "
    "_Bool _Complex _Imaginary".split()
)
_MAX_PREFIX = 40


@dataclasses.dataclass(frozen=True)
class CField:
    """One field of a generated struct: its C name, shape (``()`` a scalar) and what it holds."""

    name: str
    shape: tuple[int, ...]
    doc: str
    default: tuple[float, ...] = ()

    @property
    def size(self) -> int:
        return int(np.prod(self.shape)) if self.shape else 1

    def elements(self, ref: str) -> list[str]:
        """The C lvalues of the field's elements in row-major order, through the pointer ``ref``."""
        if not self.shape:
            return [f"{ref}->{self.name}"]
        return [f"{ref}->{self.name}" + "".join(f"[{i}]" for i in idx) for idx in np.ndindex(self.shape)]


@dataclasses.dataclass(frozen=True)
class CExport:
    """A generated C99 controller: the two files and their layout.

    Attributes
    ----------
    prefix, precision : str
        The C prefix of every name, and ``"float64"`` or ``"float32"``.
    header, source : str
        The texts of ``<prefix>.h`` and ``<prefix>.c``.
    params, inputs, outputs : tuple of CField
        The fields of ``<prefix>_params``, ``<prefix>_input`` and ``<prefix>_output``, in order.
    n_statements : int
        The scalar statements of one call of ``<prefix>_step``.
    """

    prefix: str
    precision: str
    header: str
    source: str
    params: tuple[CField, ...]
    inputs: tuple[CField, ...]
    outputs: tuple[CField, ...]
    n_statements: int

    def write(self, out_dir: str | os.PathLike) -> list[Path]:
        """Write ``<prefix>.h`` and ``<prefix>.c`` into ``out_dir``; nothing half-written is left
        behind: a new directory is filled under a temporary name and renamed into place, and into
        an existing one each file goes to a temporary file renamed over it."""
        out = Path(out_dir)
        files = ((f"{self.prefix}.h", self.header), (f"{self.prefix}.c", self.source))
        if not out.exists():
            out.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
            try:
                for name, text in files:
                    (tmp / name).write_text(text)
                tmp.chmod(0o777 & ~_umask())
                os.rename(tmp, out)
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
            return [out / name for name, _ in files]
        paths = []
        for name, text in files:
            fd, tmp_name = tempfile.mkstemp(prefix=f".{name}-", dir=out)
            try:
                with os.fdopen(fd, "w") as fh:
                    fh.write(text)
                os.chmod(tmp_name, 0o666 & ~_umask())
                os.replace(tmp_name, out / name)
            except BaseException:
                Path(tmp_name).unlink(missing_ok=True)
                raise
            paths.append(out / name)
        return paths


def _version() -> str:
    """The installed vtolpc's version, for the comment block."""
    try:
        return importlib.metadata.version("vtolpc")
    except importlib.metadata.PackageNotFoundError:
        return "(not installed)"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def check_prefix(prefix: str) -> str:
    """``prefix`` if it is a C identifier (letters, digits, ``_``, not a keyword, at most 40
    characters) that no reserved name starts with; else ``ValueError`` naming it."""
    if not isinstance(prefix, str) or not _IDENT.match(prefix):
        raise ValueError(
            f"prefix must be a C identifier (a letter or '_', then letters, digits or '_'), got {prefix!r}."
        )
    if prefix in _C_KEYWORDS:
        raise ValueError(f"prefix {prefix!r} is a C keyword; choose another, e.g. 'vtolpc_ctl'.")
    if prefix.startswith("__") or re.match(r"^_[A-Z]", prefix):
        raise ValueError(f"prefix {prefix!r} is reserved in C (a leading '__' or '_' and a capital); drop the '_'.")
    if len(prefix) > _MAX_PREFIX:
        raise ValueError(f"prefix must have at most {_MAX_PREFIX} characters, got {len(prefix)}.")
    return prefix


def _field_name(path) -> str:
    """A C field name from a pytree key path: ``.pmpc.saturation.bound`` -> ``pmpc_saturation_bound``."""
    parts = []
    for k in path:
        part = getattr(k, "name", None) or getattr(k, "key", None)
        part = str(k.idx) if part is None and hasattr(k, "idx") else str(part)
        parts.append(re.sub(r"\W", "_", part))
    name = "_".join(p for p in parts if p) or "param"
    return name if name[0].isalpha() else f"p_{name}"


def _literal(x: float, ctype: str) -> str:
    lit = float.hex(float(x))
    return lit + "f" if ctype == "float" else lit


def _layout_text(layout) -> str:
    """``z[0:3] pmpc, z[3] clock, ...``: the parts of a flat controller state."""
    return ", ".join(
        f"z[{part.offset}] {part.name}" if part.size == 1 else f"z[{part.offset}:{part.offset + part.size}] {part.name}"
        for part in layout
    )


def _modules(controller) -> str:
    """``PMPC + extraction + AC`` class names of a composition, or the controller's class name."""
    parts = [
        type(getattr(controller, m)).__name__ for m in ("pmpc", "extraction", "attitude") if hasattr(controller, m)
    ]
    return " + ".join(parts) if parts else type(controller).__name__


def export_c(
    controller: AbstractController,
    *,
    name: str = "controller",
    precision: str = "float64",
    prefix: str = "vtolpc_ctl",
    period: float = 0.002,
) -> CExport:
    """The controller as C99 source: ``<prefix>.h`` and ``<prefix>.c`` (see the module docstring).

    Parameters
    ----------
    controller : AbstractController
        Any controller (a composition by eq. (6) or a baseline).
    name : str
        Its name, written in the comment block (e.g. the registered name ``"paper"``).
    precision : ``"float64"`` (default) or ``"float32"``
        The C type of every value: ``double``, or ``float`` with float literals and the ``f``
        functions of ``<math.h>`` (``sinf``, ``tanhf``), no double-precision operation.
    prefix : str
        The prefix of every C name (a C identifier).
    period : float
        The default control period ``T_s`` (s) of the ``period`` parameter: 0.002 (500 Hz).

    Returns
    -------
    CExport

    Raises
    ------
    ValueError
        A bad ``precision``, ``prefix`` or ``period``.
    vtolpc.engines.NativeUnsupported
        The controller uses a primitive with no C99 form (named in the message).
    """
    require_x64("a C export")
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be 'float64' or 'float32', got {precision!r}.")
    check_prefix(prefix)
    if not (isinstance(period, (int, float)) and np.isfinite(period) and period > 0):
        raise ValueError(f"period must be a finite number of seconds > 0, got {period!r}.")
    dtype = np.dtype(precision)
    T, TI, _ = c_types(dtype)
    template = jax.tree_util.tree_map(lambda a: np.asarray(a, dtype), controller.initial_state())
    layout = template.layout()
    p = template.size()
    hybrid = bool(controller.hybrid)
    with_paths, treedef = _params_tree(controller, period, dtype)
    leaves = [np.asarray(a) for _, a in with_paths]
    params = _param_fields(with_paths, dtype)
    inputs = (
        CField("x", (3,), "position (m, inertial frame, e3 down)"),
        CField("v", (3,), "velocity (m/s, inertial)"),
        CField("R", (3, 3), "attitude: rotation body -> inertial, row-major R[i][j]"),
        CField("w", (3,), "body angular velocity (rad/s, body frame)"),
    ) + ((CField("z", (p,), f"controller state, layout {_layout_text(layout)}"),) if p else ())
    vec = lambda n, doc: CField(n, (3,), doc)  # noqa: E731
    outputs = (
        (CField("thrust", (), "thrust u = |Td| (N)"), vec("torque", "body torque tau (N m), eq. (6)"))
        + (
            (
                CField(
                    "z_next",
                    (p,),
                    "controller state at the next sample: "
                    + ("the jump map, then " if hybrid else "")
                    + "z + T_s z' (forward Euler)",
                ),
                CField("z_dot", (p,), "controller state rate z' (layout of z; 0 on logic and jumps)"),
            )
            if p
            else ()
        )
        + (
            vec("Td", "desired thrust vector (N, inertial)"),
            CField("Rr", (3, 3), "reference attitude Rr(Td, x)"),
            vec("wr", "reference angular velocity (rad/s)"),
            vec("wr_dot", "its derivative (rad/s^2)"),
        )
    )
    n_in = sum(f.size for f in inputs)
    n_out = sum(f.size for f in outputs)
    n_leaves = len(leaves)

    def step(*xs):
        ctl, T_s = jax.tree_util.tree_unflatten(treedef, list(xs[:n_leaves]))
        q = xs[n_leaves]
        state = State(q[0:3], q[3:6], q[6:15].reshape(3, 3), q[15:18])
        z = template.unflatten(q[18:])
        if hybrid:  # the jump map at the sample, before the feedback (as the digital loop)
            z = ctl.jump(state, z)
        out = ctl(state, z)
        parts = [out.thrust[None], out.torque]
        if p:
            parts += [z.advanced(T_s, out.z_dot).flatten(), z.flat_rate(out.z_dot)]
        parts += [out.Td, out.Rr.reshape(-1), out.wr, out.wr_dot]
        return [q, jnp.concatenate(parts)]

    closed = jax.make_jaxpr(step)(*leaves, np.zeros(n_in, dtype), np.zeros(n_out, dtype))
    prog, _, flat, _, _ = scalarize(closed, dtype, leaves, fold_zero_params=False)
    param_refs = [e for f in params for e in f.elements("p")]
    if len(param_refs) != prog.n_params:  # every float leaf is a field
        raise AssertionError(f"{len(param_refs)} parameter fields for {prog.n_params} traced parameters")
    fn = emit_c(
        prog,
        flat[n_in:],
        inputs=[e for f in inputs for e in f.elements("in")],
        params=param_refs,
        targets=[e for f in outputs for e in f.elements("out")],
        prefix=f"{prefix}_",
    )
    quat = _quaternion_function(dtype, prefix)
    gains = [f for f in params if f.name != "period"]
    header = _header(prefix, T, params, inputs, outputs, template, controller, name, precision, gains, fn.n_statements)
    source = _source(prefix, T, TI, params, inputs, outputs, fn, quat)
    return CExport(prefix, precision, header, source, params, inputs, outputs, fn.n_statements)


def _params_tree(controller, period, dtype):
    """The traced parameters ``(controller, period)``, float leaves cast to ``dtype``, with paths."""
    tree = jax.tree_util.tree_map(
        lambda a: np.asarray(a, dtype) if np.issubdtype(np.asarray(a).dtype, np.floating) else a,
        (controller, np.asarray(period, dtype)),
    )
    return jax.tree_util.tree_flatten_with_path(tree)


def param_values(controller: AbstractController, *, precision: str = "float64", period: float = 0.002) -> np.ndarray:
    """The ``<prefix>_params`` struct of ``controller`` as a flat array, in field order: the
    parameters of an export of a controller of the same structure (another scenario's target or
    nominal vehicle, other gains) without generating it again."""
    dtype = np.dtype(precision)
    with_paths, _ = _params_tree(controller, period, dtype)
    fields = _param_fields(with_paths, dtype)
    return np.concatenate([np.asarray(f.default, dtype) for f in fields])


def _param_fields(with_paths, dtype) -> tuple[CField, ...]:
    fields, seen = [], set()
    for path, a in with_paths:
        a = np.asarray(a)
        if a.dtype != dtype:
            continue  # an integer or boolean leaf is folded into the code
        name = "period" if path and getattr(path[0], "idx", None) == 1 else _field_name(path[1:])
        base, k = name, 2
        while name in seen:
            name, k = f"{base}_{k}", k + 1
        seen.add(name)
        doc = "control period T_s (s): the step of z_next" if name == "period" else jax.tree_util.keystr(path[1:])
        fields.append(CField(name, tuple(a.shape), doc, tuple(float(x) for x in a.reshape(-1))))
    return tuple(fields)


def _quaternion_function(dtype, prefix: str):
    """The scalar-first quaternion -> rotation matrix map, traced and emitted like the step."""

    def f(q, _R):
        return [q, rotation_from_quaternion(q).reshape(-1)]

    closed = jax.make_jaxpr(f)(np.zeros(4, dtype), np.zeros(9, dtype))
    prog, _, flat, _, _ = scalarize(closed, dtype)
    targets = [f"R[{i}][{j}]" for i in range(3) for j in range(3)]
    return emit_c(prog, flat[4:], inputs=[f"q[{i}]" for i in range(4)], params=[], targets=targets, prefix=f"{prefix}_")


def _decl(f: CField, T: str) -> str:
    dims = "".join(f"[{n}]" for n in f.shape)
    return f"  {T} {f.name}{dims}; /* {f.doc} */"


def _initialiser(f: CField, T: str) -> str:
    vals = [_literal(x, T) for x in f.default]
    if not f.shape:
        return vals[0]
    if len(f.shape) == 1:
        return "{" + ", ".join(vals) + "}"
    rows = np.asarray(vals, dtype=object).reshape(f.shape[0], -1)
    return "{" + ", ".join("{" + ", ".join(r) + "}" for r in rows) + "}"


def _header(prefix, T, params, inputs, outputs, template, controller, name, precision, gains, n_statements) -> str:
    guard = f"{prefix.upper()}_H"
    P = prefix.upper()
    gains_doc = "\n".join(f" *   {f.name:<28} = {', '.join(f'{x:.10g}' for x in f.default)}" for f in gains)
    z0 = np.asarray(template.flatten(), dtype=float)
    p = len(z0)
    layout = template.layout()
    lines = [
        f"/* {prefix}.h: the vtolpc controller '{name}' as a C99 function (generated by vtolpc {_version()}).",
        " *",
        f" * Composition: {_modules(controller)}, composed by eq. (6) of Roza & Maggiore,",
        ' * "A class of position controllers for underactuated VTOL vehicles", IEEE TAC 59(9), 2014.',
        f" * Precision: {precision} ({T}); {n_statements} scalar statements per call; no dynamic memory,",
        " * no global mutable state, only <math.h> and <stdint.h>; reentrant.",
        " *",
        " * Conventions: SI units. Inertial frame with e3 pointing DOWN (gravity +g e3, altitude -x[2]).",
        " * R maps body to inertial coordinates (row-major R[i][j]); w is the body angular velocity in",
        " * the body frame; the thrust acts along -R e3 (body e3 points down too). Quaternions are scalar-first",
        " * (w, x, y, z): see " + prefix + "_rotation_from_quaternion.",
        " *",
        " * Parameters (" + prefix + "_params, defaults " + P + "_PARAMS_DEFAULT):",
        gains_doc,
        " *   period                       = the control period T_s of z_next (s)",
        " * vehicle_inertia_inv must stay the inverse of vehicle_inertia when either is changed.",
        " *",
        " * Return value of " + prefix + "_step: 0 success; 1 a non-finite input, 2 a non-finite parameter,",
        " * 3 a non-finite result (e.g. a singular thrust direction): every output is then 0.",
        " */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        "#include <stdint.h>",
        "",
        "#ifdef __cplusplus",
        'extern "C" {',
        "#endif",
        "",
        "typedef struct {",
        *(_decl(f, T) for f in params),
        f"}} {prefix}_params;",
        "",
        "typedef struct {",
        *(_decl(f, T) for f in inputs),
        f"}} {prefix}_input;",
        "",
        "typedef struct {",
        *(_decl(f, T) for f in outputs),
        f"}} {prefix}_output;",
        "",
        "/* The controller's parameters as generated (designated initialiser). */",
        f"#define {P}_PARAMS_DEFAULT {{ \\",
        *(f"    .{f.name} = {_initialiser(f, T)}, \\" for f in params),
        "  }",
        "",
    ]
    if p:
        lines += [
            "/* The controller state z at the start (for "
            + prefix
            + "_input.z), and its layout: "
            + _layout_text(layout),
            "   (a part's offset and size in z[]; z_next and z_dot have the same layout). */",
            f"#define {P}_Z_INIT {{ {', '.join(_literal(x, T) for x in z0)} }}",
            f"#define {P}_Z_DIM {p}",
            *(
                line
                for part in layout
                for line in (
                    f"#define {P}_Z_{part.name.upper()} {part.offset}",
                    f"#define {P}_Z_{part.name.upper()}_SIZE {part.size}",
                )
            ),
            "",
        ]
    lines += [
        "/* The feedback at one sample: "
        + ("the jump map, then " if controller.hybrid else "")
        + "thrust, torque, z advanced by p->period, Td, Rr, wr, wr'. */",
        f"int {prefix}_step(const {prefix}_params *p, const {prefix}_input *in, {prefix}_output *out);",
        "",
        "/* R (row-major) of a scalar-first quaternion q = (w, x, y, z), normalised first.",
        "   Returns 0, or 1 (and R = 0) when q is not finite or is zero. */",
        f"int {prefix}_rotation_from_quaternion(const {T} q[4], {T} R[3][3]);",
        "",
        "#ifdef __cplusplus",
        "}",
        "#endif",
        "",
        f"#endif /* {guard} */",
        "",
    ]
    return "\n".join(lines)


def _loops(f: CField, ref: str, stmt: str) -> list[str]:
    """Nested ``for`` loops applying ``stmt`` (``@`` = the element) to every element of ``f``."""
    if not f.shape:
        return ["  " + stmt.replace("@", f"{ref}->{f.name}")]
    idx = "ijk"[: len(f.shape)]
    head = " ".join(f"for ({i} = 0; {i} < {n}; ++{i})" for i, n in zip(idx, f.shape))
    elem = f"{ref}->{f.name}" + "".join(f"[{i}]" for i in idx)
    return [f"  {head} {stmt.replace('@', elem)}"]


def _source(prefix, T, TI, params, inputs, outputs, fn, quat) -> str:
    zero = "0.0f" if T == "float" else "0.0"
    ranks = max(len(f.shape) for f in (*params, *inputs, *outputs))
    decl = f"  int {', '.join('ijk'[:ranks])};" if ranks else ""
    clear = [line for f in outputs for line in _loops(f, "out", f"@ = {zero};")]
    helpers = "\n".join(h for h in dict.fromkeys((fn.helpers + "\n" + quat.helpers).splitlines()) if h)
    lines = [
        f"/* {prefix}.c: generated by vtolpc from the traced controller; see {prefix}.h. Do not edit. */",
        f'#include "{prefix}.h"',
        "",
        "#include <math.h>",
        "#include <stdint.h>",
        "",
        *([helpers, ""] if helpers else []),
        f"static void {prefix}_clear({prefix}_output *out) {{",
        decl,
        *clear,
        "}",
        "",
        f"int {prefix}_step(const {prefix}_params *p, const {prefix}_input *in, {prefix}_output *out) {{",
        decl,
        *(line for f in inputs for line in _loops(f, "in", f"if (!isfinite(@)) {{ {prefix}_clear(out); return 1; }}")),
        *(line for f in params for line in _loops(f, "p", f"if (!isfinite(@)) {{ {prefix}_clear(out); return 2; }}")),
        "  {",
        fn.body.replace("\n", "\n  ").join(["  ", ""]),
        "  }",
        *(
            line
            for f in outputs
            for line in _loops(f, "out", f"if (!isfinite(@)) {{ {prefix}_clear(out); return 3; }}")
        ),
        "  return 0;",
        "}",
        "",
        f"int {prefix}_rotation_from_quaternion(const {T} q[4], {T} R[3][3]) {{",
        "  int i, j;",
        "  if (!isfinite(q[0]) || !isfinite(q[1]) || !isfinite(q[2]) || !isfinite(q[3]) ||",
        f"      (q[0] == {zero} && q[1] == {zero} && q[2] == {zero} && q[3] == {zero})) {{",
        f"    for (i = 0; i < 3; ++i) for (j = 0; j < 3; ++j) R[i][j] = {zero};",
        "    return 1;",
        "  }",
        quat.body,
        "  return 0;",
        "}",
        "",
    ]
    return "\n".join(line for line in lines if line is not None)
