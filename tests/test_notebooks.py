"""Notebook checks (STYLE.md section 8): pairing, stripped outputs, execution.

Each notebook is a pair in ``notebooks/``: ``NN_name.py`` in jupytext's percent
format, which is what gets reviewed, and ``NN_name.ipynb`` with no outputs, for
opening in Jupyter. ``make notebooks-sync`` (``python tests/test_notebooks.py``)
regenerates every ``.ipynb`` from its ``.py``, without outputs and keeping the cell
ids of unchanged cells so that the regenerated file diffs cleanly.

Execution runs the ``.py`` through jupytext and nbclient with the ``python3``
kernel, which jupyter_client starts with this interpreter (``sys.executable``; the
first injected cell checks that), from ``notebooks/`` as working directory and
with ``JAXPBR_SMALL=1`` so that notebooks pick small sizes. These tests carry the
``notebooks`` marker: ``make test`` runs them as its notebooks stage. The kernel's
``JAXPBR_SHARED_DATA`` is the suite's shared data folder (``tests/_shared_data.py``);
a notebook that reads it at small sizes falls back to the package's data without
it, and its execution also carries the ``shared_data`` marker.
"""

from __future__ import annotations

import re
import sys
import time
from pathlib import Path
from typing import Any

import jupytext
import nbformat
import pytest
from _shared_data import ENV_VAR, SHARED_DATA
from nbclient import NotebookClient

pytestmark = pytest.mark.notebooks

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"

# Seconds a notebook may take at small sizes on the 2-core CI machine, compile time
# included; also nbclient's per-cell limit.
NOTEBOOK_TIMEOUT = 300

# Environment of the kernel: small sizes, and the suite's rank-promotion rule.
KERNEL_ENV = {
    "JAXPBR_SMALL": "1",
    "JAX_NUMPY_RANK_PROMOTION": "raise",
    # jupyter_core warns about its path migration unless this is set.
    "JUPYTER_PLATFORM_DIRS": "1",
}

_NAME = re.compile(r"^\d{2}_[a-z0-9_]+$")

# The notebooks that read the shared data at small sizes (07 shows the glTF sample
# assets, else the demo scene); the others use only the package's data then.
SHARED_DATA_NOTEBOOKS = frozenset({"07_assets"})


def _sources() -> list[Path]:
    return sorted(NOTEBOOKS.glob("*.py"))


def _executions() -> list[Any]:
    return [
        pytest.param(
            source,
            id=source.stem,
            marks=[pytest.mark.shared_data]
            if source.stem in SHARED_DATA_NOTEBOOKS
            else [],
        )
        for source in _sources()
    ]


def _cells(notebook: nbformat.NotebookNode) -> list[tuple[str, str]]:
    return [(cell.cell_type, cell.source.strip()) for cell in notebook.cells]


def test_notebooks_exist() -> None:
    # Guards against a moved or renamed folder turning every test below into an
    # empty parametrisation, which pytest would report as a pass.
    assert _sources(), f"no notebooks found in {NOTEBOOKS}"


def test_notebook_files_are_named_and_paired() -> None:
    files = sorted(p for p in NOTEBOOKS.iterdir() if p.suffix in (".py", ".ipynb"))
    stems = {p.stem for p in files}
    problems = [
        f"{p.name}: not named NN_topic" for p in files if not _NAME.match(p.stem)
    ]
    for stem in sorted(stems):
        for suffix in (".py", ".ipynb"):
            if not (NOTEBOOKS / f"{stem}{suffix}").exists():
                problems.append(
                    f"{stem}{suffix} is missing (run `make notebooks-sync`)"
                )
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("source", _sources(), ids=lambda p: p.stem)
def test_ipynb_matches_py_and_has_no_outputs(source: Path) -> None:
    ipynb = source.with_suffix(".ipynb")
    if not ipynb.exists():
        pytest.fail(f"{ipynb.name} is missing (run `make notebooks-sync`)")
    committed = nbformat.read(ipynb, as_version=4)
    with_outputs = [
        index
        for index, cell in enumerate(committed.cells)
        if cell.cell_type == "code" and (cell.outputs or cell.execution_count)
    ]
    assert not with_outputs, (
        f"{ipynb.name}: cells {with_outputs} have outputs or execution counts "
        "(run `make notebooks-sync` to regenerate it stripped)"
    )
    assert _cells(committed) == _cells(jupytext.read(source)), (
        f"{ipynb.name} is out of sync with {source.name}, which is the reviewed "
        "file (run `make notebooks-sync`)"
    )


@pytest.mark.parametrize("source", _executions())
def test_notebook_executes(source: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for name, value in KERNEL_ENV.items():
        monkeypatch.setenv(name, value)
    monkeypatch.setenv(ENV_VAR, str(SHARED_DATA))
    notebook = jupytext.read(source)
    check = (
        "import sys\n"
        f"assert sys.prefix == {sys.prefix!r}, (sys.executable, {sys.executable!r})"
    )
    notebook.cells.insert(0, nbformat.v4.new_code_cell(check))
    client = NotebookClient(
        notebook,
        timeout=NOTEBOOK_TIMEOUT,
        kernel_name="python3",
        resources={"metadata": {"path": str(NOTEBOOKS)}},
    )
    start = time.monotonic()
    client.execute()
    elapsed = time.monotonic() - start
    assert elapsed < NOTEBOOK_TIMEOUT, (
        f"{source.name} took {elapsed:.0f} s at small sizes; the limit is "
        f"{NOTEBOOK_TIMEOUT} s"
    )


def sync_ipynb(source: Path) -> None:
    """Write ``source``'s ``.ipynb`` from it, stripped, reusing unchanged cell ids."""
    ipynb = source.with_suffix(".ipynb")
    notebook = jupytext.read(source)
    old_ids: dict[tuple[str, str], list[str]] = {}
    if ipynb.exists():
        for cell in nbformat.read(ipynb, as_version=4).cells:
            key = (cell.cell_type, cell.source.strip())
            old_ids.setdefault(key, []).append(cell.id)
    for cell in notebook.cells:
        reusable = old_ids.get((cell.cell_type, cell.source.strip()))
        if reusable:
            cell.id = reusable.pop(0)
        if cell.cell_type == "code":
            cell.outputs = []
            cell.execution_count = None
    jupytext.write(notebook, ipynb, fmt="ipynb")


if __name__ == "__main__":
    for path in _sources():
        sync_ipynb(path)
        print(f"wrote {path.with_suffix('.ipynb').relative_to(Path.cwd())}")
