"""MkDocs hook: show the docstrings' Sphinx cross-reference roles as code.

The docstrings are numpydoc, read by mkdocstrings, and name other objects with Sphinx roles
(``:class:`Vehicle```, ``:func:`~vtolpc.sim.simulate.simulate```). mkdocstrings renders the
role's target as code but leaves the role name in front of it; this hook removes the role name
and, for a ``~`` target, keeps only its last component, as Sphinx would show it.
"""

import re

_ROLE = re.compile(r":(?:class|func|meth|data|mod|attr|exc|obj):<code>(~?)([^<]*)</code>")


def _shown(match: re.Match) -> str:
    tilde, target = match.groups()
    return f"<code>{target.rsplit('.', 1)[-1] if tilde else target}</code>"


def on_page_content(html: str, **kwargs) -> str:
    return _ROLE.sub(_shown, html)
