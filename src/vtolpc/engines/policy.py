"""The engine policy: which engine runs a loop (``"auto"``, ``"native"``, ``"xla"``), and why.

Every runner, perturbed or not, asks :func:`run_engine` and gets back an
:class:`EngineReport`, the value that ``Trajectory.meta`` and ``summary.json`` record.
"""

from __future__ import annotations

import dataclasses

import jax

from vtolpc.engines.errors import NativeUnsupported
from vtolpc.engines.toolchain import toolchain_record
from vtolpc.validation import SpecError

__all__ = [
    "ENGINES",
    "EngineReport",
    "auto_declines",
    "check_engine",
    "fallback_lines",
    "run_engine",
]

ENGINES = ("auto", "native", "xla")


@dataclasses.dataclass(frozen=True)
class EngineReport:
    """Which engine ran a loop, why ``"auto"`` fell back to XLA (``note``, else ``None``) and,
    for the native engine, what built its kernel (``toolchain``: the compiler's path and
    version, the flags, whether libmvec is linked; see
    :func:`vtolpc.engines.toolchain.toolchain_record`)."""

    engine: str
    note: str | None = None
    toolchain: dict | None = None

    def as_dict(self) -> dict:
        """``{"engine": ...}`` plus ``"engine_note"`` when there is a note and
        ``"engine_toolchain"`` when there is a toolchain (the keys of ``Trajectory.meta`` and of
        ``summary.json``)."""
        out: dict[str, object] = {"engine": self.engine}
        if self.note is not None:
            out["engine_note"] = self.note
        if self.toolchain is not None:
            out["engine_toolchain"] = self.toolchain
        return out


def check_engine(engine) -> str:
    """``engine`` if it names an engine, else :class:`~vtolpc.validation.SpecError` (field
    ``"engine"``) naming the choices."""
    if engine not in ENGINES:
        raise SpecError(f"engine must be one of {', '.join(repr(e) for e in ENGINES)}, got {engine!r}.", "engine")
    return engine


def auto_declines() -> str | None:
    """Why ``engine="auto"`` should not take the native engine here (``None``: it should try).

    The native engine is CPU code; when JAX's default backend is an accelerator, ``auto`` leaves
    the loop to XLA there (``engine="native"`` still runs it on the CPU)."""
    backend = jax.default_backend()
    return None if backend == "cpu" else f"JAX's default backend is {backend}: XLA runs the loop there"


def fallback_lines(records) -> list[str]:
    """What the CLI says on stderr when ``engine="auto"`` ran XLA: one line
    ``vtolpc: note: ran on XLA: <reason>`` per distinct reason among ``records`` (mappings with
    an ``"engine_note"``, as ``Trajectory.meta`` and ``summary.json`` hold it)."""
    notes = dict.fromkeys(str(r["engine_note"]) for r in records if r and r.get("engine_note"))
    return [f"vtolpc: note: ran on XLA: {note}" for note in notes]


def run_engine(engine: str, native, xla):
    """``native()`` or ``xla()`` as ``engine`` (``"auto"``, ``"native"``, ``"xla"``) asks.

    Returns ``(result, report)``, an :class:`EngineReport` (with, when ``"auto"`` ran XLA, the
    reason; when the native engine ran, its toolchain). With ``"native"``, a loop the native
    engine cannot run raises ``ValueError`` naming the reason.
    """
    check_engine(engine)
    if engine == "xla":
        return xla(), EngineReport("xla")
    if engine == "auto":
        why = auto_declines()
        if why:
            return xla(), EngineReport("xla", why)
    try:
        result = native()
    except NativeUnsupported as e:
        if engine == "native":
            raise ValueError(f"engine='native' cannot run this loop: {e}. Use engine='auto' or engine='xla'.") from e
        return xla(), EngineReport("xla", f"native engine unavailable: {e}")
    return result, EngineReport("native", toolchain=toolchain_record())
