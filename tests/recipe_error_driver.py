"""Runs recipes in-process with bad command lines; used by tests/test_recipe_errors.py.

    python tests/recipe_error_driver.py CASES.json OUT.json

``CASES.json``: ``[[id, recipe, [arg, ...]], ...]``. Each case runs ``recipes/<recipe>.py``'s
``main`` as its command line would (``sys.argv``) and
``OUT.json`` gets ``{id: {"code": exit status, "stderr": ..., "seconds": ..., "wrote": [...]}}``
(``wrote``: the files the case left in its run directory, hydra's own and logs aside). A case that
has not failed after ``LIMIT`` seconds is stopped and reported with code ``"timeout"``: the
recipe went on to real work instead of rejecting its input.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import os
import signal
import sys
import time
import traceback
from pathlib import Path

RECIPES = Path(__file__).resolve().parents[1] / "recipes"
LIMIT = int(os.environ.get("RECIPE_DRIVER_LIMIT", "30"))


class _Timeout(Exception):
    pass


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"_recipe_{name}", RECIPES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _alarm(*_):
    raise _Timeout


def run_case(module, name: str, args: list[str], run_dir: str) -> dict:
    err, code, cwd = io.StringIO(), None, os.getcwd()
    t0 = time.perf_counter()
    signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(LIMIT)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            sys.argv = [str(RECIPES / f"{name}.py"), f"hydra.run.dir={run_dir}", *args]
            module.main()
        code = 0
    except SystemExit as exit_:
        code = exit_.code
    except _Timeout:
        code = "timeout"
    except BaseException:  # noqa: BLE001 - a raw traceback is what the test reports
        code, _ = "exception", err.write(traceback.format_exc())
    finally:
        signal.alarm(0)
        os.chdir(cwd)
    return {"code": code, "stderr": err.getvalue()[-4000:], "seconds": time.perf_counter() - t0}


def _work_files(run_dir: Path) -> list[str]:
    """What a case wrote in its run directory besides hydra's ``.hydra/`` and log files."""
    if not run_dir.is_dir():
        return []
    files = (p for p in run_dir.rglob("*") if p.is_file() and ".hydra" not in p.parts)
    return sorted(str(p.relative_to(run_dir)) for p in files if p.suffix != ".log")


def main(cases_file: str, out_file: str) -> None:
    cases = json.loads(Path(cases_file).read_text())
    modules = {name: _load(name) for name in sorted({c[1] for c in cases})}
    results = {}
    for i, (case_id, name, args) in enumerate(cases):
        run_dir = str(Path(out_file).parent / "runs" / str(i))
        results[case_id] = run_case(modules[name], name, list(args), run_dir)
        results[case_id]["wrote"] = _work_files(Path(run_dir))
    Path(out_file).write_text(json.dumps(results))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
