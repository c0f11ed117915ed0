"""Adapters that take a controller out of vtolpc: a compiled Python callable, a C99 export."""

from vtolpc.deploy.c_binding import CompiledExport
from vtolpc.deploy.c_export import CExport, export_c, param_values
from vtolpc.deploy.feedback import CompiledFeedback, compile_feedback
from vtolpc.deploy.sil import ExportedController

__all__ = [
    "CExport",
    "CompiledExport",
    "CompiledFeedback",
    "ExportedController",
    "compile_feedback",
    "export_c",
    "param_values",
]
