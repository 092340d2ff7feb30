"""MkDocs hook: an API page lists every public module of its layer.

A page line ``<!-- api: jaxhybrid.methods registry hybrid ... -->`` becomes one mkdocstrings block
(``::: jaxhybrid.methods.registry``, ...) per module of that subpackage: the named ones first, in
that order, then every other public module (alphabetically), so that a new module is documented
without editing the page.
"""

from __future__ import annotations

import re
from pathlib import Path

_MARKER = re.compile(r"^<!-- api: (?P<package>[\w.]+)(?P<order>(?: [\w]+)*) -->$", re.M)
_ROOT = Path(__file__).resolve().parents[2]


def modules(package: str, order: list[str]) -> list[str]:
    folder = _ROOT.joinpath(*package.split("."))
    found = {p.stem for p in folder.glob("*.py") if not p.stem.startswith("_")}
    found |= {p.parent.name for p in folder.glob("*/__init__.py") if not p.parent.name.startswith("_")}
    found -= {"configs", "data", "models"}  # packaged files, no API
    missing = [name for name in order if name not in found]
    if missing:
        raise ValueError(f"{package}: no module {missing}")
    return [f"{package}.{name}" for name in order + sorted(found - set(order))]


def _expand(match: re.Match) -> str:
    names = modules(match["package"], match["order"].split())
    return "\n\n".join(f"::: {name}" for name in names)


def on_page_markdown(markdown: str, **kwargs) -> str:
    return _MARKER.sub(_expand, markdown)
