"""A griffe extension (mkdocs.yml, mkdocstrings' python handler: ``extensions``): Sphinx roles become links.

The docstrings cross-reference in Sphinx's roles (``:func:`resolve```, ``:class:`~evojax_rl.rollout.RolloutConfig```,
``:mod:`evojax_rl.cpu```), which mkdocstrings, reading markdown, showed as raw text on the API page. Once the
package is loaded (every module visited, so names resolve), this rewrites each role of each docstring into an
autorefs cross-reference to the object's full path, resolved in the docstring's own scope as Sphinx resolves
it (a bare name against the module's members and imports; ``~`` shows only the last component). Where the site
renders that object the reference is a link; elsewhere it shows the name as code: the references are optional,
so ``mkdocs build --strict`` does not warn about the objects the API page leaves out. A name that does not
resolve at all is shown as code too.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

ROLE = re.compile(r":(?:py:)?(?P<role>func|class|meth|attr|mod|data|obj|exc|const):`(?P<tilde>~?)(?P<target>[\w.]+)`")
_ERRORS = (KeyError, ValueError, griffe.AliasResolutionError, griffe.CyclicAliasError)


def _canonical(path: str, role: str, loader: griffe.GriffeLoader) -> str:
    """``path`` with its aliases followed (``evojax_rl.load`` -> ``evojax_rl.trained.load``), where it can be.

    A role other than ``:mod:`` that names a module holding a namesake (``:func:`evojax_rl.evolve```: the
    package re-exports ``evojax_rl.evolve.evolve`` under the module's name) means the namesake."""
    try:
        found = loader.modules_collection[path]
        found = found.final_target if found.is_alias else found
        if role != "mod" and found.is_module and found.name in found.members:
            namesake = found.members[found.name]
            found = namesake.final_target if namesake.is_alias else namesake
        return found.path
    except _ERRORS:
        return path


def resolve(obj: griffe.Object, target: str, loader: griffe.GriffeLoader, role: str = "obj") -> str | None:
    """The full path that ``target`` names in ``obj``'s docstring (in a ``:role:``), or None."""
    head, _, rest = target.partition(".")
    if head == obj.package.name:
        path = target
    else:
        try:
            path = obj.resolve(head) + (f".{rest}" if rest else "")
        except (griffe.NameResolutionError, griffe.AliasResolutionError, griffe.CyclicAliasError):
            return None
    return _canonical(path, role, loader)


def rewrite(text: str, obj: griffe.Object, loader: griffe.GriffeLoader) -> str:
    """``text`` with every Sphinx role replaced by an optional autorefs reference (or code)."""

    def replace(match: re.Match) -> str:
        target = match["target"]
        title = target.rsplit(".", 1)[-1] if match["tilde"] else target
        path = resolve(obj, target, loader, match["role"])
        if path is None:
            return f"`{title}`"
        return f'<autoref identifier="{path}" optional><code>{title}</code></autoref>'

    return ROLE.sub(replace, text)


def _objects(obj: griffe.Object):
    yield obj
    for member in obj.members.values():
        if not member.is_alias:
            yield from _objects(member)


class SphinxRoles(griffe.Extension):
    """Rewrites the Sphinx roles of every docstring of a loaded package (see the module's docstring)."""

    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs: Any) -> None:
        for obj in _objects(pkg):
            if obj.docstring is not None and ":`" in obj.docstring.value:
                obj.docstring.value = rewrite(obj.docstring.value, obj, loader)

    # griffe before 1.5 names the event so (a second pass finds no role left: rewriting is idempotent)
    on_package_loaded = on_package
