"""Every exercise's checker passes on the master solution and fails on the stub (issue #2, item 7).

For each notebook, the setup cell and the ``## Exercises`` section are run twice, each in its
own fresh kernel: as written (every cell must succeed, every ``# CHECK`` cell included) and as
the student copy of ``make student`` (solutions replaced by ``raise NotImplementedError``), where
every ``# CHECK`` cell must raise.  The two kernels run side by side (most of a run is the
kernel's start and imports, which use one core each); they share nothing but the folder.
"""
from __future__ import annotations

import asyncio

import pytest
from nbclient import NotebookClient

import notebooks as nbs

PATHS = [p for p in nbs.notebook_paths() if nbs.exercise_start(nbs.read(p)) is not None]


def _client(nb, cwd, allow_errors):
    return NotebookClient(nb, timeout=300, kernel_name="python3", allow_errors=allow_errors,
                          resources={"metadata": {"path": str(cwd)}})


def _run_side_by_side(notebooks, cwd, allow_errors):
    """Execute each notebook in its own kernel, concurrently; returns them executed."""
    async def run_all():
        await asyncio.gather(*(_client(nb, cwd, allow_errors).async_execute() for nb in notebooks))
    asyncio.run(run_all())
    return notebooks


def _errors(cell):
    return [o for o in cell.get("outputs", []) if o.get("output_type") == "error"]


def test_student_stub_replaces_solution_only():
    text = "def f(x):\n    y = 2\n    ### BEGIN SOLUTION\n    return x + y\n    ### END SOLUTION\n"
    out = nbs.stub_source(text, "Exercise 1")
    assert out == 'def f(x):\n    y = 2\n    raise NotImplementedError("Exercise 1: your solution goes here")'
    with pytest.raises(ValueError, match="without"):
        nbs.stub_source("### BEGIN SOLUTION\nx = 1\n")
    with pytest.raises(ValueError, match="without"):
        nbs.stub_source("x = 1\n### END SOLUTION\n")


@pytest.mark.parametrize("path", PATHS, ids=[p.name for p in PATHS])
def test_checkers_pass_on_master_and_fail_on_stub(path):
    master = nbs.read(path)
    ex, student = _run_side_by_side([nbs.exercise_notebook(master), nbs.exercise_notebook(nbs.student_copy(master))],
                                    path.parent, allow_errors=True)
    failed = [(i, _errors(c)[0]["ename"] + ": " + _errors(c)[0]["evalue"])
              for i, c in enumerate(ex.cells) if _errors(c)]
    assert not failed, f"{path.name}: the master's exercises section fails: {failed}"
    checks = [c for c in ex.cells if nbs.is_check_cell(c)]
    assert checks, f"{path.name}: no checker cells"

    passing = [nbs.source(c).splitlines()[:2] for c in student.cells
               if nbs.is_check_cell(c) and not _errors(c)]
    assert not passing, f"{path.name}: these checkers pass on the unsolved stub: {passing}"
