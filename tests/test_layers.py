"""The package's imports form layers: no cycle between its parts, no import from a higher layer.

Every module under ``torchrl_maple/`` is parsed (not imported) and every ``import
torchrl_maple...`` / ``from torchrl_maple... import`` in it is read, at module level and inside
functions alike. A *part* is a subpackage (``data``, ``envs``, ...) or a top-level module
(``errors``, ``checkpoint``, ...); ``__init__`` is the root package itself. ``LAYERS`` lists the
parts from the bottom up (``docs/layers.md`` is the same map for readers): a part may import its
own layer and the layers below it, never one above, and the parts' import graph has no cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "torchrl_maple"

LAYERS = (
    # what every layer may use: exceptions, TensorDict keys, safe files, precision, range checks
    ("bottom", ("errors", "keys", "io", "precision", "ranges", "console", "allocator")),
    # datasets; the checkpoint format sits beside them (it records package versions, a data
    # util), and so does summary.json's validating reader (a file format; it imports only errors)
    ("data", ("data", "checkpoint", "summaries")),
    ("networks", ("modules", "world_model")),
    # the model env and the real-env evaluation of a policy (the trainers' Evaluation hook uses it)
    ("envs", ("envs", "evaluation")),
    ("objectives", ("objectives",)),
    # the trainers; the algorithm registry at their bottom (names, kinds, builders by reference)
    ("trainers", ("algorithms", "trainers")),
    # typed run configs (each checks its own values: the trainer, algo and world_model
    # sections, the run settings) and the builders of losses, envs and trainers from them
    ("configs", ("configs",)),
    ("algorithms", ("baselines", "behavior")),
    ("deploy", ("deploy",)),
    ("results", ("report",)),
    # the recipe layer: hydra apps and the root package's facades
    ("recipes", ("cli", "__init__")),
)

EXCEPTIONS: dict[tuple[str, str], str] = {
    # (importing module, imported part): why it is allowed for now
}
"""Upward imports not removed yet, each with its reason. Keep this short."""

RANK = {part: i for i, (_, parts) in enumerate(LAYERS) for part in parts}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _part(module: str) -> str:
    """The part of ``torchrl_maple.X...``: ``X`` (``__init__`` for the root package)."""
    bits = module.split(".")
    return bits[1] if len(bits) > 1 else "__init__"


def _is_submodule(dotted: str) -> bool:
    rel = Path(*dotted.split(".")[1:])
    return (PACKAGE / rel).with_suffix(".py").is_file() or (PACKAGE / rel / "__init__.py").is_file()


def _imports(path: Path):
    """``(line, imported module)`` for every import of the package in ``path``, at any depth."""
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "torchrl_maple":
                    yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolve against the importing package
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            if base.split(".")[0] != "torchrl_maple":
                continue
            for alias in node.names:
                # `from torchrl_maple import keys` imports the submodule, not the root package
                sub = f"{base}.{alias.name}"
                yield node.lineno, sub if _is_submodule(sub) else base


def _edges():
    """``(importer module, file:line, imported module)`` of every import between two parts."""
    edges = []
    for path in sorted(PACKAGE.rglob("*.py")):
        module = _module_name(path)
        for line, imported in _imports(path):
            if _part(imported) != _part(module):
                edges.append((module, f"{path.relative_to(ROOT)}:{line}", imported))
    return edges


EDGES = _edges()


def test_every_part_has_a_layer():
    parts = {_part(_module_name(p)) for p in PACKAGE.rglob("*.py")}
    missing = sorted(parts - set(RANK))
    assert not missing, (
        f"parts not in LAYERS (add each to its layer, here and in docs/layers.md): {missing}"
    )


def test_every_layer_part_exists():
    parts = {_part(_module_name(p)) for p in PACKAGE.rglob("*.py")}
    stale = sorted(set(RANK) - parts)
    assert not stale, (
        f"LAYERS names parts that are gone (drop them here and in docs/layers.md): {stale}"
    )


def test_no_part_imports_a_higher_layer():
    upward = set()
    for module, where, imported in EDGES:
        src, dst = _part(module), _part(imported)
        up = src in RANK and dst in RANK and RANK[dst] > RANK[src]
        if up and (module, dst) not in EXCEPTIONS:
            upward.add(
                f"{where}: {module} ({LAYERS[RANK[src]][0]}) imports {imported} "
                f"({LAYERS[RANK[dst]][0]})"
            )
    assert not upward, "imports from a higher layer:\n" + "\n".join(sorted(upward))


def test_exceptions_are_still_needed():
    used = {(module, _part(imported)) for module, _, imported in EDGES}
    stale = sorted(set(EXCEPTIONS) - used)
    assert not stale, f"EXCEPTIONS no longer needed (remove them): {stale}"


def test_no_import_cycle_between_parts():
    graph: dict[str, set[str]] = {}
    where: dict[tuple[str, str], str] = {}
    for module, line, imported in EDGES:
        src, dst = _part(module), _part(imported)
        graph.setdefault(src, set()).add(dst)
        where.setdefault((src, dst), line)
    cycles = []
    for start in sorted(graph):  # a path from a part back to itself
        stack, seen = [(start, [start])], set()
        while stack:
            node, trail = stack.pop()
            for nxt in sorted(graph.get(node, ())):
                if nxt == start:
                    hops = [*trail, start]
                    cycles.append(
                        " -> ".join(hops)
                        + "  ("
                        + ", ".join(where[(a, b)] for a, b in zip(hops, hops[1:]))
                        + ")"
                    )
                elif nxt not in seen:
                    seen.add(nxt)
                    stack.append((nxt, [*trail, nxt]))
    assert not cycles, "import cycles between parts:\n" + "\n".join(sorted(set(cycles)))


@pytest.mark.parametrize(
    "importer, imported, expected",
    [
        ("data", "trainers", True),
        ("trainers", "data", False),
        ("world_model", "envs", True),
        ("cli", "deploy", False),
        ("errors", "ranges", False),
    ],
)
def test_the_rank_order_is_the_documented_one(importer, imported, expected):
    assert (RANK[imported] > RANK[importer]) is expected
