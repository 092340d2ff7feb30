"""Griffe extension for the API reference: the docstrings' reST markup as Markdown.

The docstrings are Google style with a few reST constructs, which mkdocstrings would print verbatim:

* ``:func:`jaxhybrid.x.y``` (and ``:class:``, ``:meth:``, ``:mod:``, ``:attr:``, ``:data:``) becomes a
  cross-reference when the target is a full ``jaxhybrid.`` path, and inline code otherwise; a leading
  ``~`` shows only the last name, as in Sphinx.
* ``:math:`x``` becomes ``$x$`` and a ``.. math::`` directive a ``$$ ... $$`` block (MathJax through
  ``pymdownx.arithmatex``).
"""

from __future__ import annotations

import re

import griffe

_ROLE = re.compile(r":(?:py:)?(func|class|meth|mod|attr|data|obj|exc):`(~?)([^`]+)`")
_MATH = re.compile(r":math:`([^`]+)`")
_DIRECTIVE = re.compile(r"^(?P<indent>[ \t]*)\.\. math::[ \t]*(?P<rest>.*)$")


def _role(match: re.Match) -> str:
    _, tilde, target = match.groups()
    target = target.strip()
    shown = target.rsplit(".", 1)[-1] if tilde else target
    if target.startswith("jaxhybrid."):
        return f"[`{shown}`][{target}]"
    return f"`{shown}`"


def _math_blocks(text: str) -> str:
    lines = text.split("\n")
    out: list[str] = []
    i = 0
    while i < len(lines):
        match = _DIRECTIVE.match(lines[i])
        if not match:
            out.append(lines[i])
            i += 1
            continue
        indent = match["indent"]
        body = [match["rest"]] if match["rest"].strip() else []
        i += 1
        while i < len(lines) and (not lines[i].strip() or len(lines[i]) - len(lines[i].lstrip()) > len(indent)):
            body.append(lines[i].strip())
            i += 1
        while body and not body[-1]:
            body.pop()
        if out and out[-1].strip():
            out.append("")
        out.extend([indent + "$$", *(indent + b for b in body if b), indent + "$$", ""])
    return "\n".join(out)


def convert(text: str) -> str:
    """Return ``text`` with the reST roles and math directives written as Markdown."""
    text = _math_blocks(text)
    text = _MATH.sub(lambda m: f"${m[1].strip()}$", text)
    return _ROLE.sub(_role, text)


class RestRoles(griffe.Extension):
    """Rewrite every loaded docstring once (see the module docstring)."""

    def on_object(self, *, obj, **kwargs) -> None:  # noqa: D401 - griffe hook
        if obj.docstring is not None:
            obj.docstring.value = convert(obj.docstring.value)
