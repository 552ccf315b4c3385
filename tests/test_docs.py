"""The front door: the README's shape and examples, the API reference site, the version.

The README is what a reader sees first, so its promises are tested: at most 250 lines, the two
set-up commands first, nothing dated, no local paths or tracker words, and Python examples that
use only names the package has (and, in the slow test, run as written). The site is built with
``mkdocs build --strict`` (a broken reference or a missing page fails) and must contain the
reference pages of the library's main entry points.
"""

from __future__ import annotations

import ast
import importlib
import importlib.metadata
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import torchrl_maple

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def _python_blocks(path: Path) -> list[str]:
    """The ```python fenced blocks of a markdown file, in order."""
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)


def _imported_names(code: str) -> list[tuple[str, str]]:
    """``(module, name)`` for every ``from module import name`` in ``code``."""
    tree = ast.parse(code)
    return [
        (node.module, alias.name)
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and node.module
        for alias in node.names
    ]


def test_readme_is_short_and_starts_with_the_two_commands():
    lines = README.read_text().splitlines()
    assert len(lines) <= 250, f"README.md has {len(lines)} lines, at most 250"
    assert lines[0].startswith("# ")
    body = [line for line in lines[1:6] if line.strip() and not line.startswith("```")]
    assert body[0].startswith("make demo"), body
    assert body[1].startswith("make test"), body


def test_readme_has_no_dates_local_paths_or_tracker_words():
    text = README.read_text()
    assert not re.search(r"20\d\d-\d\d-\d\d", text), "a date in README.md"
    assert "/work/" not in text and "/root/" not in text, "a local path in README.md"
    assert not re.search(r"issue \d", text, flags=re.I), "a tracker reference in README.md"


LOCAL_PATH = re.compile(r"(?<![\w.])/(?:work|tmp|home|root|Users)/[\w.+-]")


def _user_pages() -> list[Path]:
    """The guides (``docs/*.md``), the recipes' configs and docstrings: what a user reads."""
    return [
        *sorted((ROOT / "docs").glob("*.md")),
        *sorted((ROOT / "recipes").rglob("*.yaml")),
        *sorted((ROOT / "recipes").glob("*.py")),
    ]


@pytest.mark.parametrize("page", _user_pages(), ids=lambda p: str(p.relative_to(ROOT)))
def test_user_pages_have_no_dates_local_paths_or_tracker_words(page):
    """Findings and their dates belong in ``docs/results/``; the guides speak to users."""
    text = page.read_text()
    where = page.relative_to(ROOT)
    assert not re.search(r"20\d\d-\d\d-\d\d", text), f"a date in {where}"
    assert not LOCAL_PATH.search(text), f"a local path in {where}: write ROOT/..."
    assert not re.search(r"\bissue \d", text, flags=re.I), f"a tracker reference in {where}"
    assert not re.search(r"\b(this|last|next) session\b", text, flags=re.I), f"{where}"


def test_results_reports_have_no_local_paths():
    """Dated reports may name dates, not this machine's folders (``ROOT/...`` instead)."""
    files = [
        p
        for p in (ROOT / "docs" / "results").rglob("*")
        if p.is_file() and p.suffix in {".md", ".json", ".csv", ".yaml"}
    ]
    assert files
    found = [str(p.relative_to(ROOT)) for p in files if LOCAL_PATH.search(p.read_text())]
    assert not found, f"local paths in {found[:5]} ({len(found)} files): write ROOT/..."


def test_readme_has_the_promised_sections():
    text = README.read_text()
    for needle in ("pip install", "load_policy", "perturb=", "MapleTrainer", "@inproceedings"):
        assert needle in text, needle
    for algo in ("MAPLE-200", "MOPO", "IQL", "CQL", "TD3+BC", "BC"):
        assert f"| {algo} |" in text, algo
    assert "docs/results/cpu_budget/README.md" in text


def test_readme_links_point_at_files_that_exist():
    targets = re.findall(r"\]\(([^)#\s]+)", README.read_text())
    local = [t for t in targets if not t.startswith(("http://", "https://"))]
    assert local
    missing = [t for t in local if not (ROOT / t).exists()]
    assert not missing, f"README.md links to missing files: {missing}"


@pytest.mark.parametrize("page", ["README.md", "docs/composing.md"])
def test_every_name_the_examples_import_exists(page):
    blocks = _python_blocks(ROOT / page)
    assert blocks, f"no python example in {page}"
    names = [pair for code in blocks for pair in _imported_names(code)]
    assert names
    for module, name in names:
        assert hasattr(importlib.import_module(module), name), f"{page}: {module}.{name}"


@pytest.mark.slow
def test_readme_examples_run_as_written(tmp_path):
    """The training example, then the loading one on its output (~35 s of CPU)."""
    train, deploy = _python_blocks(README)[:2]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    for code in (train, deploy):
        out = subprocess.run(
            [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True
        )
        assert out.returncode == 0, out.stderr[-3000:]
    assert (tmp_path / "outputs/quickstart/summary.json").is_file()
    assert (tmp_path / "outputs/quickstart/checkpoints/checkpoint.pt").is_file()
    assert "gravity:0.5" in out.stdout and "gravity:1.5" in out.stdout


def _ledger_cell(task: str, algo: str) -> str:
    """``last / best`` of the ledger's seeds as the README writes them: mean +- std (ddof=1)."""
    runs = sorted((ROOT / "docs/results/cpu_budget/ledger" / task / algo).glob("seed_*"))
    summaries = [json.loads((run / "summary.json").read_text()) for run in runs]
    cells = []
    for key in ("last_normalized_score", "best_normalized_score"):
        values = np.array([summary[key] for summary in summaries])
        cells.append(f"{values.mean():.1f} +- {values.std(ddof=1):.1f}")
    return " / ".join(cells).replace("-0.0", "0.0")


def test_readme_results_table_is_the_ledger_with_sample_std():
    rows = {}
    for line in README.read_text().splitlines():
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        if len(cells) == 6 and cells[1].replace(",", "").isdigit():
            rows[cells[0]] = cells[3:]
    algos = {"BC": "bc", "TD3+BC": "td3bc", "IQL": "iql", "CQL": "cql", "MOPO": "mopo"}
    assert set(algos) <= set(rows), rows.keys()
    tasks = ("halfcheetah-medium", "hopper-medium", "walker2d-medium")
    for label, algo in algos.items():
        expected = [_ledger_cell(task, algo) for task in tasks]
        assert rows[label] == expected, (label, rows[label], expected)


def test_docs_site_builds_strict_with_the_reference_pages(tmp_path):
    site = tmp_path / "site"
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    out = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    pages = {
        "api/envs/index.html": "torchrl_maple.envs.make_model_env",
        "api/objectives/index.html": "torchrl_maple.objectives.make_maple_loss",
        "api/deploy/index.html": "torchrl_maple.deploy.load_policy",
        "api/trainers/index.html": "torchrl_maple.trainers.MapleTrainer",
        "api/world_model/index.html": "torchrl_maple.world_model.train_world_model",
        "api/data/index.html": "torchrl_maple.data.read_d4rl",
    }
    for page, anchor in pages.items():
        html = (site / page).read_text()
        assert f'id="{anchor}"' in html, (page, anchor)
    for guide in ("composing", "deviations", "speed", "results/cpu_budget"):
        assert (site / guide / "index.html").is_file(), guide


def test_version_is_pyproject_version():
    text = (ROOT / "pyproject.toml").read_text()  # tomllib is 3.11+; the package supports 3.10
    version = re.search(r'^\[project\]$.*?^version = "([^"]+)"$', text, flags=re.S | re.M)
    assert version, "no version in pyproject.toml's [project]"
    assert torchrl_maple.__version__ == version.group(1)


def test_installed_metadata_has_the_extras():
    meta = importlib.metadata.metadata("torchrl_maple")
    extras = set(meta.get_all("Provides-Extra") or [])
    assert {"tensorboard", "wandb", "docs", "all", "dev"} <= extras, extras
    assert meta["Version"] == torchrl_maple.__version__
    assert "MIT" in (meta["License"] or "")
