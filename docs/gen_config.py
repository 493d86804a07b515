"""The config-key reference, generated from evojax_rl.config (the keys' names, types, defaults and help texts).

``python docs/gen_config.py`` rewrites the tables of docs/config.md between their markers (``<!-- config keys
-->`` ... ``<!-- /config keys -->``, the same for ``task families``), so the page reads on GitHub as in the built
site; ``--check`` only says whether the page is stale (exit status 1), as tests/test_docs.py does. As a mkdocs
hook (mkdocs.yml: ``hooks: [docs/gen_config.py]``) it fills the markers of every page at build time, so the
site never shows a stale table. Nothing between the markers is written by hand: a new key (one
``checks.setting`` line) reaches the page with its help text.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import re
import sys
import typing

from evojax_rl import config
from evojax_rl.rollout import RolloutConfig

PAGE = pathlib.Path(__file__).resolve().parent / "config.md"
MARKERS = ("config keys", "task families")
KEYS_MARKER, FAMILIES_MARKER = (f"<!-- {name} -->" for name in MARKERS)


def _cell(text: str) -> str:
    """Text for a markdown table cell: pipes escaped, one line."""
    return " ".join(str(text).split()).replace("|", "\\|")


def _prose(text: str) -> str:
    """A help text as cell prose: ``<name>`` would be taken for an HTML tag."""
    return _cell(text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;"))


def _type(hint) -> str:
    """``int | None``: a pipe inside a code span does not split a table cell, and must not be escaped there."""
    if isinstance(hint, type):
        return hint.__name__
    return str(hint).replace("typing.", "")


def _value(value) -> str:
    """A key's default as it is written in a TOML config file (``None``: the key is left unset)."""
    if value is None:
        return "unset"
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    if isinstance(value, dict):
        return "`{}`" if not value else f"`{json.dumps(value)}`"
    return f"`{json.dumps(value)}`"


def _flag(key: str, hint) -> str:
    spelled = config.FIELDS[key].metadata.get("flag")
    if spelled == "":
        return f"`--set {key}.NAME=VALUE`"
    flag = config.flag_of(key)
    if hint is bool or set(typing.get_args(hint)) - {type(None)} == {bool}:
        return f"`{flag}` / `--no-{flag[2:]}`"
    return f"`{flag}`"


def keys_table() -> str:
    """One row per key of :data:`evojax_rl.config.KEYS`, in its order: key, flag, type, default, help."""
    hints = typing.get_type_hints(config.RunConfig)
    hints.update(typing.get_type_hints(RolloutConfig))
    rollout = {field.name for field in dataclasses.fields(RolloutConfig)}
    rows = ["| key | flag | type | default | what it sets |", "| --- | --- | --- | --- | --- |"]
    for key in config.KEYS:
        metadata = config.FIELDS[key].metadata
        notes = []
        if key in rollout:
            notes.append("a `RolloutConfig` field")
        if not metadata.get("identity", True):
            notes.append("not part of the checkpoint fingerprint")
        help_text = metadata["help"] + (f" ({'; '.join(notes)})" if notes else "")
        rows.append(f"| `{key}` | {_flag(key, hints[key])} | `{_type(hints[key])}` | "
                    f"{_cell(_value(config.DEFAULTS[key]))} | {_prose(help_text)} |")
    return "\n".join(rows)


def families_table() -> str:
    """One row per task family of :data:`evojax_rl.config.TASK_FAMILIES`: its own keys, defaults, refusals."""
    rows = ["| tasks | keys for these tasks only | defaults of keys left unset | refused keys | policies |",
            "| --- | --- | --- | --- | --- |"]
    for family in (*config.TASK_FAMILIES, config.OTHER_TASKS):
        label = "every other task" if family is config.OTHER_TASKS else f"`{family.label}`"
        keys = ", ".join(f"`{key}`" for key in family.keys) or "—"
        defaults = ", ".join(f"`{key}` {_value(value)}" for key, value in family.defaults.items()) or "—"
        if family.unless and family.defaults:
            defaults += " (unless " + " or ".join(f"`{key}`" for key in family.unless) + " is set)"
        refuses = "; ".join(f"`{key}` {reason}" for key, reason in family.refuses.items()) or "—"
        policies = ", ".join(family.policies)
        rows.append(f"| {label} | {_cell(keys)} | {_cell(defaults)} | {_prose(refuses)} | {policies} |")
    return "\n".join(rows)


def fill(markdown: str) -> str:
    """``markdown`` with each marker pair's content replaced by its generated table (pages without them
    unchanged)."""
    tables = {"config keys": keys_table(), "task families": families_table()}
    for name in MARKERS:
        pattern = re.compile(rf"(<!-- {name} -->\n).*?(<!-- /{name} -->)", flags=re.S)
        markdown = pattern.sub(lambda match: match.group(1) + tables[name] + "\n" + match.group(2), markdown)
    return markdown


def on_page_markdown(markdown: str, **kwargs) -> str:
    """mkdocs hook: the generated tables, current at every build."""
    return fill(markdown)


if __name__ == "__main__":
    page = PAGE.read_text()
    current = fill(page)
    if "--check" in sys.argv[1:]:
        sys.exit(0 if current == page else f"{PAGE} is stale: run python docs/gen_config.py")
    PAGE.write_text(current)
