"""notebooks/walkthrough.ipynb runs top to bottom on a smoke checkpoint (nbclient, a real
kernel), says what to do when the checkpoint is missing, and is committed without outputs."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import nbformat
import pytest
from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError

from vdiff.config import load_config
from vdiff.training.train import train

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
WALKTHROUGH = NOTEBOOKS / "walkthrough.ipynb"
_spec = importlib.util.spec_from_file_location("strip_outputs", NOTEBOOKS / "strip_outputs.py")
strip_outputs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(strip_outputs)
# Small enough for one core: 4 candidates, 4 of the smoke model's 8 denoising steps, 1 episode.
PARAMS = {"VDIFF_K": "4", "VDIFF_SAMPLING_STEPS": "4", "VDIFF_EPISODES": "1", "VDIFF_SEED": "0",
          "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


@pytest.fixture(scope="module")
def smoke_checkpoint(tmp_path_factory) -> Path:
    """A smoke-budget run (its own small dataset, in-training evaluation on 1 episode so that
    eval/score is logged, no final evaluation) -> its last.ckpt."""
    root = tmp_path_factory.mktemp("smoke")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VDIFF_DATA_DIR", str(root / "data"))
        cfg = load_config(["budget=smoke", f"run_dir={root / 'runs'}", "train.progress=false",
                           "eval.episodes=1", "eval.final_episodes=0"])
        run = Path(train(cfg)["run_dir"])
    return run / "checkpoints" / "last.ckpt"


def _kernel_name(tmp_path: Path, monkeypatch) -> str:
    """"python3" when jupyter_client finds that spec inside this venv and it starts this
    interpreter (ipykernel installs it under sys.prefix with argv "python", which
    jupyter_client replaces by sys.executable); otherwise a spec in tmp_path that runs
    sys.executable, found through JUPYTER_PATH."""
    try:
        spec = KernelSpecManager().get_kernel_spec("python3")
        inside = Path(spec.resource_dir).resolve().is_relative_to(Path(sys.prefix).resolve())
        if inside and spec.argv[0] in ("python", "python3", sys.executable):
            return "python3"
    except NoSuchKernel:
        pass
    kernel_dir = tmp_path / "jupyter" / "kernels" / "vdiff-test"
    kernel_dir.mkdir(parents=True)
    (kernel_dir / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "vdiff test", "language": "python"}))
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "jupyter"))
    return "vdiff-test"


def _execute(nb, tmp_path, monkeypatch, **env: str):
    for key, value in {**PARAMS, **env}.items():
        monkeypatch.setenv(key, value)  # the kernel inherits the environment
    client = NotebookClient(nb, timeout=120, kernel_name=_kernel_name(tmp_path, monkeypatch),
                            resources={"metadata": {"path": str(NOTEBOOKS)}})  # cwd as Jupyter's
    return client.execute()


def test_walkthrough_runs_on_the_smoke_checkpoint(smoke_checkpoint, tmp_path, monkeypatch):
    nb = nbformat.read(WALKTHROUGH, as_version=4)
    executed = _execute(nb, tmp_path, monkeypatch, VDIFF_CHECKPOINT=str(smoke_checkpoint))
    outputs = [o for c in executed.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    figures = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(figures) >= 4  # the decision, the episode, the evaluator's panels, the scalars
    text = "".join(o.get("text", "") for o in outputs)
    assert "candidate  3" in text and "return" in text and "eval/score" in text


def test_walkthrough_says_how_to_make_a_missing_checkpoint(tmp_path, monkeypatch):
    nb = nbformat.read(WALKTHROUGH, as_version=4)
    check = next(i for i, c in enumerate(nb.cells) if "FileNotFoundError" in c.source)
    nb.cells = nb.cells[: check + 1]  # the check comes before the heavy imports
    with pytest.raises(CellExecutionError, match="make train"):
        _execute(nb, tmp_path, monkeypatch, VDIFF_CHECKPOINT=str(tmp_path / "missing.ckpt"))


def test_committed_notebooks_have_no_outputs():
    for path in sorted(NOTEBOOKS.glob("*.ipynb")):
        nb = nbformat.read(path, as_version=4)
        nbformat.validate(nb)
        dirty = [i for i, c in enumerate(nb.cells)
                 if c.cell_type == "code" and (c.outputs or c.execution_count is not None)]
        assert not dirty, (f"{path.name}: cells {dirty} have outputs; run "
                           f".venv/bin/python notebooks/strip_outputs.py before committing")
    assert strip_outputs.main(["--check"]) == 0


def test_strip_outputs_clears_an_executed_notebook(tmp_path):
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("1 + 1")])
    nb.cells[0].outputs = [nbformat.v4.new_output("execute_result", {"text/plain": "2"},
                                                  execution_count=1)]
    nb.cells[0].execution_count = 1
    nb.cells[0].metadata["execution"] = {"iopub.status.busy": "2024-01-01T00:00:00Z"}
    path = tmp_path / "dirty.ipynb"
    nbformat.write(nb, path)
    assert strip_outputs.main(["--check", str(path)]) == 1
    assert nbformat.read(path, as_version=4).cells[0].outputs  # --check changes nothing
    assert strip_outputs.main([str(path)]) == 0
    clean = nbformat.read(path, as_version=4)
    assert clean.cells[0].outputs == [] and clean.cells[0].execution_count is None
    assert "execution" not in clean.cells[0].metadata
    assert strip_outputs.main(["--check", str(path)]) == 0
