"""The changed-dynamics suite of paper Table 5: six deployment tests of policies trained offline.

Policies trained on the medium datasets are deployed in envs whose physics differ from where the
data was gathered: Walker2d with density (``mass``) x0.5 / x1.5, HalfCheetah with gravity
x0.5 / x1.5, Hopper with friction x0.5 / x1.5. :func:`run_table5` evaluates a set of run
directories on the cases of their env family (and the original env), :func:`table5_markdown`
writes a table with the paper's numbers beside ours; the paper's were obtained on D4RL's
datasets (``-v2``), ours on whatever dataset each run was trained on, so the table says so.
:func:`read_table5` and :func:`merge_rows` add runs to a table written before, whose runs need
not exist any more (a sweep's root may be gone; its ``table5.json`` is the record). Every row
records its protocol (evaluation seed, episodes, step limit, deterministic actions, the run's
training budget); one cell never mixes two protocols unless asked (``mix_protocols``).
"""

from __future__ import annotations

import json
import statistics
from collections import defaultdict
from pathlib import Path

from tqdm.auto import tqdm

from torchrl_maple.algorithms import display_name
from torchrl_maple.data import env_family
from torchrl_maple.deploy.evaluate import evaluate_deployed
from torchrl_maple.deploy.policy import load_policy
from torchrl_maple.errors import ResultsError, ResultsNotFoundError
from torchrl_maple.ranges import is_finite_number
from torchrl_maple.summaries import protocol_diffs, read_summary

TABLE5_CASES: list[tuple[str, str, float]] = [
    ("walker2d", "mass", 0.5),
    ("walker2d", "mass", 1.5),
    ("halfcheetah", "gravity", 0.5),
    ("halfcheetah", "gravity", 1.5),
    ("hopper", "friction", 0.5),
    ("hopper", "friction", 1.5),
]
"""(env family, field, factor) of the paper's six cases (all on the medium datasets)."""

PAPER_COLUMNS = ("MAPLE-200", "MAPLE-20", "MOPO-200", "MOPO-20", "CQL")
PAPER_TABLE5: dict[tuple[str, str, float], tuple[float, ...]] = {
    ("walker2d", "mass", 0.5): (78.5, 5.5, 0.0, 49.4, 10.8),
    ("walker2d", "mass", 1.5): (83.2, 5.6, 0.0, 9.4, 16.2),
    ("halfcheetah", "gravity", 0.5): (30.0, 36.0, 39.5, 44.0, 21.3),
    ("halfcheetah", "gravity", 1.5): (41.2, 32.2, 38.8, 33.6, 31.7),
    ("hopper", "friction", 0.5): (33.0, 12.0, 12.2, 15.6, 1.2),
    ("hopper", "friction", 1.5): (21.1, 13.2, 21.4, 12.6, 1.4),
}
"""Paper Table 5 (normalized scores, D4RL medium-v2 data, >= 3 seeds), columns PAPER_COLUMNS."""

TASK_NAMES = {"walker2d": "Walker2d-medium", "halfcheetah": "HalfCheetah-medium"}
TASK_NAMES["hopper"] = "Hopper-medium"
FIELD_NAMES = {"mass": "density", "gravity": "gravity", "friction": "friction"}


def cases_for(env_id: str) -> list[tuple[str, str, float]]:
    """The Table 5 cases of ``env_id``'s family (``[]`` for other envs)."""
    family = env_family(env_id)
    return [case for case in TABLE5_CASES if case[0] == family]


def run_table5(
    run_dirs,
    *,
    episodes: int = 10,
    seed: int = 0,
    original: bool = True,
    max_steps: int | None = None,
    deterministic: bool = True,
    progress: bool = True,
) -> list[dict]:
    """Evaluate every run on its family's cases (and, with ``original``, the unchanged env).

    Returns one row per (run, case): ``run_dir``, ``algo``, ``label``, ``dataset``, ``family``,
    ``field``, ``factor`` (``None`` for the original env), the evaluation's numbers and its
    ``protocol`` (``seed``, ``episodes``, ``max_steps``, ``deterministic`` and the run's training
    ``budget``, from its ``summary.json`` when it has one). A run directory given twice is
    evaluated once.
    """
    unique = list(dict.fromkeys(str(Path(d).resolve()) for d in run_dirs))
    dirs = [next(str(d) for d in run_dirs if str(Path(d).resolve()) == u) for u in unique]
    policies = [(d, load_policy(d)) for d in dirs]  # every run checked first
    jobs = []
    for run_dir, policy in policies:
        cases = cases_for(policy.spec.env_id)
        if not cases:
            raise ValueError(
                f"run {run_dir!r} was trained on {policy.spec.env_id!r}: Table 5 has cases "
                "only for walker2d, halfcheetah and hopper"
            )
        todo = ([(cases[0][0], None, None)] if original else []) + cases
        jobs += [(run_dir, policy, case) for case in todo]
    rows = []
    for run_dir, policy, (family, field, factor) in tqdm(jobs, desc="table5", disable=not progress):
        perturb = {field: factor} if field else None
        result = evaluate_deployed(
            policy,
            perturb=perturb,
            episodes=episodes,
            seed=seed,
            max_steps=max_steps,
            deterministic=deterministic,
        )
        protocol = dict(
            seed=int(seed),
            episodes=int(episodes),
            max_steps=None if max_steps is None else int(max_steps),
            deterministic=bool(deterministic),
            budget=_run_budget(policy.run_dir),
        )
        rows.append(
            dict(
                run_dir=run_dir,
                algo=policy.spec.algo,
                label=display_name(policy.spec.algo),  # the registry's label
                dataset=policy.spec.extra.get("dataset"),
                epoch=policy.spec.extra.get("epoch"),
                family=family,
                field=field,
                factor=factor,
                **{k: result[k] for k in ("return", "return_std", "normalized_score", "episodes")},
                protocol=protocol,
            )
        )
    return rows


def _run_budget(run_dir) -> str | None:
    """The training budget a run's ``summary.json`` records (``None``: none, or unreadable)."""
    if run_dir is None or not (Path(run_dir) / "summary.json").is_file():
        return None
    summary = read_summary(Path(run_dir) / "summary.json")  # a damaged file: a warning
    return None if summary is None else summary.get("budget")


ROW_KEYS = ("run_dir", "algo", "label", "family", "field", "factor", "normalized_score", "episodes")
"""The keys :func:`table5_markdown` reads from every row of :func:`run_table5`."""


def read_table5(path) -> dict:
    """A ``table5.json`` the suite wrote (``{"rows": [...], "episodes": N}``), checked row by row.

    Raises :class:`ResultsError` (naming the file, the row and the fix) for a file that is
    missing, is not JSON or holds rows without the keys of :data:`ROW_KEYS`.
    """
    path = Path(path)
    fix = "pass merge=DIR/table5.json, a file written by recipes/evaluate.py suite=table5"
    if not path.is_file():
        raise ResultsNotFoundError(path, "no such file", fix)
    try:
        table = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ResultsError(path, f"not a JSON file ({err})", fix) from None
    rows = table.get("rows") if isinstance(table, dict) else None
    if not isinstance(rows, list):
        raise ResultsError(path, "has no list 'rows'", fix)
    for i, row in enumerate(rows):
        missing = [k for k in ROW_KEYS if not isinstance(row, dict) or k not in row]
        if missing:
            raise ResultsError(path, f"rows[{i}] lacks {', '.join(missing)}", fix)
        score = row["normalized_score"]
        if score is not None and not is_finite_number(score):
            raise ResultsError(path, f"rows[{i}] has normalized_score={score!r}", fix)
        protocol = row.get("protocol")
        if protocol is not None and not isinstance(protocol, dict):
            raise ResultsError(path, f"rows[{i}] has protocol={protocol!r:.60}, not an object", fix)
    return table


def table_protocol(rows: list[dict]) -> dict:
    """The protocol entries every row shares (``{}`` for rows that record none)."""
    protocols = [r.get("protocol") or {} for r in rows]
    if not protocols:
        return {}
    shared = dict(protocols[0])
    for p in protocols[1:]:
        shared = {k: v for k, v in shared.items() if k in p and p[k] == v}
    return shared


def check_cell_protocols(rows: list[dict], where: object = "table5") -> None:
    """Each cell (task, change, algorithm label) holds rows of one protocol.

    Raises:
        ResultsError: naming the cell and every entry that differs, with the runs.
    """
    cells: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        cells[(r["family"], r["field"], r["factor"], r["label"])].append(r)
    for (family, field, factor, label), cell in cells.items():
        diffs = protocol_diffs((str(r["run_dir"]), r.get("protocol") or {}) for r in cell)
        if diffs:
            change = f"{field} x {factor}" if field else "original"
            raise ResultsError(
                where,
                f"the cell {family} / {change} / {label} would mix protocols, in "
                + "; ".join(diffs),
                "evaluate the runs again with one protocol (seed=, episodes=, max_steps=, "
                "deterministic=), or pass mix_protocols=true to keep them in one cell",
            )


def merge_rows(kept: list[dict], new: list[dict], *, mix_protocols: bool = False) -> list[dict]:
    """The rows of ``kept`` whose run was not evaluated again, then ``new``.

    Runs are matched by their resolved ``run_dir``, so a run passed again replaces its old rows
    (and a run is never counted twice). Unless ``mix_protocols``, a cell whose rows were
    evaluated under different protocols (:func:`check_cell_protocols`) is refused.
    """
    fresh = {str(Path(r["run_dir"]).resolve()) for r in new}
    rows = [r for r in kept if str(Path(r["run_dir"]).resolve()) not in fresh] + list(new)
    if not mix_protocols:
        check_cell_protocols(rows, "merge")
    return rows


def _ours(rows: list[dict]) -> tuple[list[str], dict]:
    labels = sorted({r["label"] for r in rows}, key=lambda s: (s not in PAPER_COLUMNS, s))
    cells = defaultdict(list)
    for r in rows:
        if r["normalized_score"] is not None:
            cells[(r["family"], r["field"], r["factor"], r["label"])].append(r["normalized_score"])
    return labels, cells


def _fmt(scores: list[float]) -> str:
    if not scores:
        return "-"
    if len(scores) == 1:
        return f"{scores[0]:.1f}"
    return f"{statistics.mean(scores):.1f} +- {statistics.stdev(scores):.1f} ({len(scores)})"


def table5_markdown(rows: list[dict]) -> str:
    """A Markdown table like Table 5: our normalized scores, then the paper's (D4RL data)."""
    labels, cells = _ours(rows)
    head = ["Task", "Env. change", *(f"ours {x}" for x in labels)]
    head += [f"paper {x} (D4RL data)" for x in PAPER_COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    families = {r["family"] for r in rows}
    for family in ("walker2d", "halfcheetah", "hopper"):
        if family not in families:
            continue
        field = next(f for fam, f, _ in TABLE5_CASES if fam == family)
        for factor in (None, 0.5, 1.5):
            case = (family, field if factor else None, factor)
            if factor is None and not any(k[:3] == case for k in cells):
                continue
            change = f"{FIELD_NAMES[field]} x {int(factor * 100)}%" if factor else "original"
            ours = [_fmt(cells.get((*case, x), [])) for x in labels]
            paper = PAPER_TABLE5.get((family, field, factor), ("-",) * len(PAPER_COLUMNS))
            lines.append("| " + " | ".join([TASK_NAMES[family], change, *ours, *map(str, paper)]))
    lines[2:] = [line + " |" for line in lines[2:]]
    lines.append(_average_row(labels, cells))
    runs = sorted({(r["label"], r["run_dir"], str(r["dataset"]), r.get("epoch")) for r in rows})
    notes = [
        f"- ours {label}: `{run}` (epoch {epoch}), trained on `{data}`"
        for label, run, data, epoch in runs
    ]
    shared = table_protocol(rows)
    if shared:
        notes.append("- protocol: " + ", ".join(f"{k}={v}" for k, v in sorted(shared.items())))
    return "\n".join(lines + ["", *notes]) + "\n"


def _average_row(labels: list[str], cells: dict) -> str:
    """Mean over the six cases; ours only where a label has all six."""
    ours = []
    for label in labels:
        scores = [statistics.mean(cells[(*c, label)]) for c in TABLE5_CASES if (*c, label) in cells]
        ours.append(f"{statistics.mean(scores):.1f}" if len(scores) == len(TABLE5_CASES) else "-")
    paper = [f"{statistics.mean(col):.1f}" for col in zip(*PAPER_TABLE5.values(), strict=True)]
    return "| **average** | six cases | " + " | ".join(ours + paper) + " |"
