"""Adapters that take a controller out of vtolpc: a compiled Python callable."""

from vtolpc.deploy.feedback import CompiledFeedback, compile_feedback

__all__ = ["CompiledFeedback", "compile_feedback"]
