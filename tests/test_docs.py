"""The documentation: the config page lists every key, the site builds with warnings as errors, links resolve."""

from __future__ import annotations

import importlib.util
import os
import pathlib
import re
import subprocess
import sys

import pytest

from evojax_rl import config

ROOT = pathlib.Path(__file__).resolve().parents[1]


def gen_config():
    spec = importlib.util.spec_from_file_location("gen_config", ROOT / "docs" / "gen_config.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_config_page_lists_every_key_with_its_help():
    generator = gen_config()
    table = generator.keys_table()
    rows = [line for line in table.splitlines()[2:]]
    assert [re.match(r"\| `(\w+)` \|", row).group(1) for row in rows] == list(config.KEYS)
    for key in config.KEYS:
        row = next(row for row in rows if row.startswith(f"| `{key}` |"))
        first_words = " ".join(config.FIELDS[key].metadata["help"].split()[:4])
        assert first_words.replace("<", "&lt;").replace(">", "&gt;") in row, (key, row)
    families = generator.families_table()
    for family in config.TASK_FAMILIES:
        assert f"`{family.label}`" in families
    page = (ROOT / "docs" / "config.md").read_text()
    assert table in page and families in page, "docs/config.md is stale: run python docs/gen_config.py"
    assert generator.fill(page) == page


def test_the_site_builds_strict(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    built = (tmp_path / "site" / "config" / "index.html").read_text()
    for key in config.KEYS:
        assert f"<code>{key}</code>" in built, key
    api = (tmp_path / "site" / "api" / "index.html").read_text()
    assert "evojax_rl.evolve.evolve" in api
    # The docstrings' Sphinx roles (docs/sphinx_roles.py): links where the page documents the object (evolve's
    # :class:`~evojax_rl.rollout.RolloutConfig`), code elsewhere (:mod:`evojax_rl.checkpoint`); never raw.
    raw = re.findall(r":(?:func|class|meth|attr|mod|data):`", api)
    assert not raw, f"{len(raw)} Sphinx roles shown as text"
    assert re.search(r'<a class="autorefs autorefs-internal"[^>]*href="#evojax_rl\.rollout\.RolloutConfig"><code>'
                     r"RolloutConfig</code></a>", api)
    assert '<span title="evojax_rl.checkpoint"><code>evojax_rl.checkpoint</code></span>' in api


def test_readme_and_pages_link_to_files_that_exist():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    for page in pages:
        for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
            if re.match(r"[a-z]+:", target) or target.startswith("#"):
                continue
            path = (page.parent / target.split("#")[0]).resolve()
            assert path.exists(), f"{page.name} links to {target}, which does not exist"
    readme = (ROOT / "README.md").read_text()
    assert 'pip install -e ".[docs]" && mkdocs build --strict' in readme      # the documented command
