"""A griffe extension for the docs build: Sphinx roles in docstrings become Markdown code.

The package's docstrings cross-reference with reST roles (``:class:`~quadsmc_gym.x.Y```,
``:func:`fly```); mkdocstrings renders Markdown, where such a role would show as raw text. This
turns each role into a code span of its target (the last component after a ``~``).
"""

from __future__ import annotations

import re
from typing import Any

import griffe

_ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|data|attr|obj|exc|const):`(~?)([^`]+)`")


def _code(match: re.Match[str]) -> str:
    tilde, target = match.groups()
    shown = target.rsplit(".", 1)[-1] if tilde else target
    return f"`{shown}`"


def convert_roles(text: str) -> str:
    """``text`` with every Sphinx role replaced by a code span of its target."""
    return _ROLE.sub(_code, text)


class SphinxRoles(griffe.Extension):
    """Rewrite the docstring of every loaded object (module, class, function, attribute)."""

    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        if obj.docstring is not None:
            obj.docstring.value = convert_roles(obj.docstring.value)
