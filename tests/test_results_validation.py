"""Results, run folders, stopped runs and protocols (issue 33, items 5, 7, 8): malformed files
are named and skipped (or refused with ``--strict``), never a traceback; a stopped run is never
counted as finished; a cell never mixes protocols unless asked; a run is counted once."""

from __future__ import annotations

import csv
import json
import logging

import pytest

from torchrl_maple.baselines.summary import stopped_summary
from torchrl_maple.cli.sweep_job import finished_summary
from torchrl_maple.deploy.table5 import check_cell_protocols, merge_rows
from torchrl_maple.errors import NonFiniteError, ResultsError
from torchrl_maple.report import main as report_main
from torchrl_maple.report import write_report
from torchrl_maple.summaries import (
    find_summaries,
    folder_seed,
    read_eval_csv,
    read_summary,
    run_states,
    summary_finished,
)
from torchrl_maple.summaries import main as summaries_main


def _write(root, task, algo, seed, folder=None, **fields):
    d = root / task / algo / (folder or f"seed_{seed}")
    d.mkdir(parents=True, exist_ok=True)
    summary = dict(task=task, algo=algo, seed=seed, budget="cpu", **fields)
    (d / "summary.json").write_text(json.dumps(summary))
    return d / "summary.json"


@pytest.fixture()
def root(tmp_path):
    r = tmp_path / "root"
    for seed, last in ((0, 10.0), (1, 30.0)):
        _write(r, "hopper-medium", "bc", seed, last_normalized_score=last)
    return r


def _cells(path):
    with open(path) as f:
        return {(r["task"], r["algo"]): r for r in csv.DictReader(f)}


MALFORMED = [
    ('{"task": "hopper-medium", "algo": "bc", "seed": "two"}', "seed='two'"),
    ('{"task": "hopper-medium", "algo": "bc", "seed": false}', "seed=False"),
    ('{"task": "hopper-medium", "algo": "bc", "seed": 7, "curve": "up"}', "curve='up'"),
    ('{"task": "hopper-medium", "algo": "bc", "seed": 7, "curve": [1, 2]}', "curve[0]=1"),
    (
        '{"task": "hopper-medium", "algo": "bc", "seed": 7, '
        '"curve": [{"normalized_score": "high"}]}',
        "curve[0].normalized_score='high'",
    ),
    ('{"task": "hopper-medium", "algo": "bc", "seed": 7, "best_return": Infinity}', "best_return"),
    ('{"task": "hopper-medium", "algo": 3, "seed": 7}', "algo=3"),
    ('{"task": "hopper-medium", "algo": "bc", "seed": 7, "status": "done"}', "status='done'"),
    ('{"task": "hopper-medium", "algo": "bc", "seed": 7, "budget": [1]}', "budget=[1]"),
    ('{"task": "hopper-medium", "algo": "bc", "seed": 8}', "seed=8 but its folder is seed_7"),
    ('["task", "algo"]', "holds a list"),
    ("\xff\xfe not text", "not a JSON summary"),
]


@pytest.mark.parametrize(("text", "named"), MALFORMED)
def test_a_malformed_summary_is_named_and_skipped_or_refused_with_strict(
    root, tmp_path, caplog, text, named
):
    bad = root / "hopper-medium" / "bc" / "seed_7" / "summary.json"
    bad.parent.mkdir(parents=True)
    bad.write_bytes(text.encode("latin-1"))
    with caplog.at_level(logging.WARNING):
        files = write_report(root, tmp_path / "out", reps=50)
    assert named in caplog.text and "seed_7/summary.json" in caplog.text
    cells = _cells(files["results.csv"])
    assert cells[("hopper-medium", "bc")]["n_seeds"] == "2"  # the two good runs only
    assert float(cells[("hopper-medium", "bc")]["last_mean"]) == pytest.approx(20.0)
    with pytest.raises(ResultsError, match="seed_7/summary.json"):
        write_report(root, tmp_path / "out2", reps=50, strict=True)


def test_the_report_cli_skips_with_a_warning_and_refuses_with_strict(root, tmp_path, capsys):
    bad = root / "hopper-medium" / "bc" / "seed_4" / "summary.json"
    bad.parent.mkdir(parents=True)
    bad.write_text('{"task": "hopper-medium", "algo": "bc", "seed": null}')
    report_main([str(root), "--out", str(tmp_path / "out"), "--reps", "20"])
    assert (tmp_path / "out" / "results.md").is_file()
    with pytest.raises(SystemExit) as exit_:
        report_main([str(root), "--out", str(tmp_path / "strict"), "--strict"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and "seed=None" in err and "Traceback" not in err
    assert not (tmp_path / "strict").exists()


def test_report_out_an_existing_file_is_one_line_or_overwritten(root, tmp_path, capsys):
    target = tmp_path / "results.txt"
    target.write_text("keep me")
    with pytest.raises(SystemExit) as exit_:
        report_main([str(root), "--out", str(target), "--reps", "20"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and "existing file" in err and "--overwrite" in err
    assert target.read_text() == "keep me"
    report_main([str(root), "--out", str(target), "--reps", "20", "--overwrite"])
    assert (target / "results.csv").is_file()


def test_a_folder_given_twice_or_copied_counts_once_and_a_conflict_is_named(root, tmp_path, caplog):
    files = write_report([root, root, root / "hopper-medium"], tmp_path / "out", reps=20)
    assert _cells(files["results.csv"])[("hopper-medium", "bc")]["n_seeds"] == "2"
    ledger = tmp_path / "ledger"
    _write(ledger, "hopper-medium", "bc", 0, last_normalized_score=10.0)  # the same run, copied
    assert len(find_summaries([root, ledger])) == 2
    _write(ledger, "hopper-medium", "bc", 1, last_normalized_score=99.0)  # the same run, differs
    with caplog.at_level(logging.WARNING):
        runs = find_summaries([root, ledger])
    assert len(runs) == 2 and "a second, different summary of run hopper-medium/bc/1" in caplog.text
    with pytest.raises(ResultsError, match="different summary"):
        find_summaries([root, ledger], strict=True)


def test_run_folders_and_csv_logs_are_validated(tmp_path, caplog):
    assert folder_seed(tmp_path / "seed_12") == 12
    for name in ("seed_abc", "seed_-1", "seed_", "seed_1.5"):
        with pytest.raises(ResultsError, match="seed_<int>"):
            folder_seed(tmp_path / name)
    good, bad = tmp_path / "good.csv", tmp_path / "bad.csv"
    good.write_text("1,2.5\n2,3.5\n")
    assert read_eval_csv(good) == [(1.0, 2.5), (2.0, 3.5)]
    for text in ("1,high\n", "1\n", "1,nan\n", "epoch,score\n"):
        bad.write_text(text)
        with caplog.at_level(logging.WARNING):
            assert read_eval_csv(bad) is None
        assert "bad.csv" in caplog.text
        with pytest.raises(ResultsError, match="bad.csv: row 1"):
            read_eval_csv(bad, strict=True)


def test_the_status_view_names_bad_folders_and_files_and_never_tracebacks(
    root, tmp_path, capsys, caplog
):
    (root / "hopper-medium" / "bc" / "seed_abc").mkdir()
    log_dir = root / "hopper-medium" / "iql" / "seed_0" / "logs" / "x" / "scalars" / "eval"
    log_dir.mkdir(parents=True)  # a job with no summary yet: running, or killed (resumed)
    (log_dir / "normalized_score.csv").write_text("1,fast\n")
    damaged = _write(root, "hopper-medium", "cql", 0)
    damaged.write_text('{"task": "hopper-medium", "algo": "cql", "seed": "abc"}')
    with caplog.at_level(logging.WARNING):
        rows = summaries_main(["status", str(root)])
    out = capsys.readouterr().out
    assert "seed_abc" in caplog.text and "cql/seed_0/summary.json" in caplog.text
    states = {(r["algo"], r["seed"]): r["state"] for r in rows}
    assert states == {
        ("bc", 0): "finished",
        ("bc", 1): "finished",
        ("cql", 0): "invalid",
        ("iql", 0): "running",
    }
    assert "2 finished, 0 stopped, 1 running, 1 invalid" in out
    assert "hopper-medium/bc/seed_1: finished (last 30.0, best -)" in out
    with pytest.raises(SystemExit) as exit_:
        summaries_main(["status", str(root), "--strict"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and "seed_abc" in err and "Traceback" not in err


def test_a_stopped_run_is_listed_apart_rerun_by_the_sweep_and_never_averaged(
    root, tmp_path, caplog
):
    d = root / "hopper-medium" / "bc" / "seed_2"
    d.mkdir()
    err = NonFiniteError("loss_actor became NaN or inf at update 7")
    partial = {
        "curve": [{"epoch": 1, "updates": 5, "normalized_score": 90.0}],
        "last_normalized_score": 90.0,
    }
    summary = stopped_summary(
        err,
        partial,
        algo="bc",
        seed=2,
        budget="cpu",
        env_id="Hopper-v5",
        dataset=_NoData(),
        task="hopper-medium",
    )
    (d / "summary.json").write_text(json.dumps(summary))
    assert summary["status"] == "stopped" and "NonFiniteError: loss_actor" in summary["reason"]
    assert not summary_finished(d / "summary.json")
    assert read_summary(d / "summary.json")["status"] == "stopped"
    with caplog.at_level(logging.WARNING):
        files = write_report(root, tmp_path / "out", reps=20)
    cell = _cells(files["results.csv"])[("hopper-medium", "bc")]
    assert cell["n_seeds"] == "2" and float(cell["last_mean"]) == pytest.approx(20.0)
    md = files["results.md"].read_text()
    assert "Stopped runs, not in the averages (1)" in md and "seed 2: NonFiniteError" in md
    with open(files["stopped.csv"]) as f:
        assert [r["seed"] for r in csv.DictReader(f)] == ["2"]
    assert "1 stopped run(s) left out" in caplog.text
    # an older trainer's partial summary (a "stopped" entry, no status) is stopped too
    (d / "summary.json").write_text(json.dumps({**partial, "stopped": "NaN at update 7"}))
    assert not summary_finished(d / "summary.json")
    # the multirun's job runs it again (finished_summary: None), the status view says stopped
    assert finished_summary(d, algo="bc", seed=2) is None
    states = {(r["algo"], r["seed"]): r for r in run_states(root)}
    assert states[("bc", 2)]["state"] == "stopped" and "NaN" in states[("bc", 2)]["reason"]
    (d / "summary.json").write_text(json.dumps({**summary, "status": "finished"}))
    assert finished_summary(d, algo="bc", seed=2) is not None
    assert {r["seed"]: r["state"] for r in run_states(root)}[2] == "finished"


class _NoData:
    path = None
    metadata: dict = {}


def _runs(protocols):
    return [
        {"task": "hopper-medium", "algo": "bc", "seed": i, "last_normalized_score": 10.0 * i, **p}
        for i, p in enumerate(protocols)
    ]


def test_the_report_refuses_to_average_two_protocols_in_one_cell(tmp_path, capsys):
    root = tmp_path / "root"
    _write(root, "hopper-medium", "bc", 0, last_normalized_score=70.0)
    smoke = _write(root, "hopper-medium", "bc", 1, last_normalized_score=10.0)
    smoke.write_text(json.dumps({**json.loads(smoke.read_text()), "budget": "smoke"}))
    with pytest.raises(
        ResultsError,
        match=r"hopper-medium/bc: .* budget: 'cpu' \(seed_0\), "
        r"'smoke' \(seed_1\)",
    ):
        write_report(root, tmp_path / "out", reps=20)
    with pytest.raises(SystemExit) as exit_:
        report_main([str(root), "--out", str(tmp_path / "cli")])
    assert exit_.value.code == 2 and "--mix-protocols" in capsys.readouterr().err
    files = write_report(root, tmp_path / "out", reps=20, mix_protocols=True)
    assert _cells(files["results.csv"])[("hopper-medium", "bc")]["budget"] == "cpu+smoke"
    # evaluation protocols: one run evaluated with 5 episodes, the other with 10
    for seed, episodes in ((0, 10), (1, 5)):
        _write(
            root,
            "hopper-medium",
            "bc",
            seed,
            last_normalized_score=1.0,
            protocol={
                "seed": 10000,
                "episodes": episodes,
                "max_steps": None,
                "deterministic": True,
            },
        )
    with pytest.raises(ResultsError, match=r"episodes: 10 \(seed_0\), 5 \(seed_1\)"):
        write_report(root, tmp_path / "out", reps=20)


def _row(run_dir, label, score, **protocol):
    return dict(
        run_dir=run_dir,
        algo=label.lower(),
        label=label,
        dataset="d",
        epoch=1,
        family="hopper",
        field="friction",
        factor=0.5,
        normalized_score=score,
        episodes=protocol.get("episodes", 10),
        protocol=protocol,
    )


def test_table5_merge_refuses_mixed_protocols_in_one_cell_unless_asked(tmp_path):
    base = dict(seed=0, episodes=10, max_steps=None, deterministic=True, budget="cpu")
    kept = [_row("/gone/a", "CQL", 1.0, **base)]
    for change in ({"seed": 3}, {"max_steps": 100}, {"deterministic": False}, {"budget": "smoke"}):
        new = [_row(str(tmp_path / "b"), "CQL", 2.0, **{**base, **change})]
        key = next(iter(change))
        with pytest.raises(ResultsError, match=f"hopper / friction x 0.5 / CQL .*{key}: "):
            merge_rows(kept, new)
        assert len(merge_rows(kept, new, mix_protocols=True)) == 2
    other_label = [_row(str(tmp_path / "c"), "BC", 2.0, **{**base, "budget": "smoke"})]
    assert len(merge_rows(kept, other_label)) == 2  # another cell may have its own budget
    check_cell_protocols([_row("/x", "CQL", 1.0), _row("/y", "CQL", 2.0, **base)])  # old rows


def test_evaluate_merge_with_another_evaluation_protocol_is_refused_before_loading(tmp_path):
    from omegaconf import OmegaConf

    from torchrl_maple.deploy.runs import check_merged_table
    from torchrl_maple.errors import ConfigError

    table = tmp_path / "table5.json"
    base = dict(seed=0, episodes=10, max_steps=None, deterministic=True, budget="cpu")
    table.write_text(json.dumps({"rows": [_row("/gone/a", "CQL", 1.0, **base)]}))
    plain = OmegaConf.to_container(
        OmegaConf.create({"seed": 0, "episodes": 10, "max_steps": None, "deterministic": True})
    )
    check_merged_table("merge", str(table), plain)  # the same protocol
    named = r"seed=5: the table in merge=.*seed: 5 \(this evaluation\), 0 \(/gone/a\)"
    with pytest.raises(ConfigError, match=named):
        check_merged_table("merge", str(table), {**plain, "seed": 5})
    check_merged_table("merge", str(table), {**plain, "seed": 5, "mix_protocols": True})


def test_evaluation_files_are_validated(tmp_path, caplog):
    from torchrl_maple.summaries import read_evaluation

    path = tmp_path / "eval.json"
    path.write_text(json.dumps({"return": 5.0, "normalized_score": None, "episodes": 3}))
    assert read_evaluation(path)["episodes"] == 3
    for text, named in (
        ('{"return": NaN, "episodes": 3}', "return=nan"),
        ('{"return": 1.0, "episodes": 0}', "episodes=0"),
        ('{"return": 1.0, "episodes": "3"}', "episodes='3'"),
        ("[1, 2]", "holds a list"),
    ):
        path.write_text(text)
        with caplog.at_level(logging.WARNING):
            assert read_evaluation(path) is None
        assert named in caplog.text
        with pytest.raises(ResultsError, match=named):
            read_evaluation(path, strict=True)


def test_run_table5_evaluates_a_run_given_twice_once_and_records_the_protocol(
    tmp_path, monkeypatch
):
    from types import SimpleNamespace

    from torchrl_maple.deploy import table5

    run = tmp_path / "run"

    run.mkdir()
    (run / "summary.json").write_text(
        json.dumps({"task": "hopper-medium", "algo": "cql", "seed": 0, "budget": "smoke"})
    )
    spec = SimpleNamespace(env_id="Hopper-v5", algo="cql", extra={"dataset": "d", "epoch": 2})
    monkeypatch.setattr(table5, "load_policy", lambda d: SimpleNamespace(spec=spec, run_dir=d))
    calls = []

    def evaluate(policy, **kwargs):
        calls.append(kwargs)
        return {"return": 1.0, "return_std": 0.0, "normalized_score": 3.0, "episodes": 2}

    monkeypatch.setattr(table5, "evaluate_deployed", evaluate)
    rows = table5.run_table5(
        [run, str(run), f"{run}/../run"],
        episodes=2,
        seed=4,
        max_steps=9,
        deterministic=False,
        progress=False,
    )
    assert len(rows) == 3 and len(calls) == 3  # one run: the original env and two changes
    assert rows[0]["protocol"] == {
        "seed": 4,
        "episodes": 2,
        "max_steps": 9,
        "deterministic": False,
        "budget": "smoke",
    }
    assert all(c["deterministic"] is False and c["seed"] == 4 for c in calls)
    assert "protocol: budget=smoke, deterministic=False" in table5.table5_markdown(rows)
