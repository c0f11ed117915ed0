"""Adapters that take a controller out of vtolpc: a compiled Python callable."""

from vtolpc.deploy.feedback import compile_feedback

__all__ = ["compile_feedback"]
