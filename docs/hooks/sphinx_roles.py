"""A Griffe extension for the API reference: the package's docstrings cross-reference in Sphinx's
roles (:func:`run`, :class:`~riplmi.RiplmiError`, :mod:`riplmi.loop.engine`), which Markdown does
not read. Each role becomes the name in code, linked to the object's entry in the reference where
it has one (an optional cross-reference: a name the reference does not render stays plain code,
so it never fails the strict build). Names are resolved as Python would, in the scope of the
object whose docstring it is."""

from __future__ import annotations

import html
import re

import griffe

_ROLE = re.compile(r":(?:py:)?(?:func|meth|class|mod|attr|data|exc|obj|const):`(?P<target>[^`]+)`")


def _resolve(obj: griffe.Object, target: str) -> str | None:
    """The full path of ``target`` seen from ``obj``, or None."""
    if target.startswith("riplmi"):
        return target
    head, _, rest = target.partition(".")
    scope = obj
    while scope is not None:
        try:
            path = scope.resolve(head)
        except (griffe.NameResolutionError, AttributeError, KeyError, ValueError):
            scope = scope.parent
            continue
        return f"{path}.{rest}" if rest else path
    return None


def _rewrite(obj: griffe.Object) -> None:
    doc = obj.docstring
    if doc is None or ":`" not in doc.value:
        return

    def sub(m: re.Match) -> str:
        target = m["target"].strip()
        short = target.startswith("~")
        target = target.lstrip("~")
        title = target.rsplit(".", 1)[-1] if short else target
        path = _resolve(obj, target)
        code = f"<code>{html.escape(title)}</code>"
        if path is None:
            return code
        return f'<autoref identifier="{html.escape(path)}" optional>{code}</autoref>'

    doc.value = _ROLE.sub(sub, doc.value)


class SphinxRoles(griffe.Extension):
    def on_package(self, *, pkg: griffe.Module, **kwargs) -> None:  # noqa: ARG002
        seen: set[int] = set()

        def walk(obj: griffe.Object) -> None:
            if id(obj) in seen:
                return
            seen.add(id(obj))
            _rewrite(obj)
            for member in obj.members.values():
                if not member.is_alias:
                    walk(member)

        walk(pkg)
