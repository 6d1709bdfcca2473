"""examples/transition.ipynb runs headless (nbclient on an ipykernel, each cell bounded
in time) without an error and draws its figure and its table."""

from __future__ import annotations

from pathlib import Path

import nbclient
import nbformat
import pytest

NOTEBOOK = Path(__file__).resolve().parents[1] / "examples" / "transition.ipynb"


@pytest.mark.timeout(400)
@pytest.mark.slow
def test_the_transition_notebook_runs_and_draws_its_figures(tmp_path):
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=240, startup_timeout=60,
                                     kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError on the first cell that fails
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    # the two runs' normal force around the impact; the three-cycle runs' estimates
    assert len(images) == 2
    tables = [o for o in outputs if "text/html" in o.get("data", {})
              and "peak_normal_force_N" in o["data"]["text/html"]]
    assert len(tables) == 1 and "transition" in tables[0]["data"]["text/html"]
    per_cycle = [o for o in outputs if "text/html" in o.get("data", {})
                 and "observed_peak_per_cycle_N" in o["data"]["text/html"]]
    assert len(per_cycle) == 1
    assert list(tmp_path.iterdir()) == []  # the runs stay in memory
