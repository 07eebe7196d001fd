"""docs/world.md's notebook example runs as written and does what it says (three trials line up)."""

from pathlib import Path

import numpy as np

DOC = Path(__file__).resolve().parents[2] / "docs" / "world.md"


def test_the_notebook_example_runs():
    text = DOC.read_text()
    code = text.split("## The world and the brain from Python (no Zenoh)", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    scope: dict = {}
    exec(compile(code, str(DOC), "exec"), scope)  # noqa: S102 - our own documentation
    from swarmd.control import formation_error

    obs, diag = scope["obs"], scope["diag"]
    assert abs(diag["d1_m"][0] - 0.370) < 1e-3
    for b in range(3):
        assert formation_error(obs["pose"][b][:, :2], np.array([1.0, 0.0]), 0.370)["error"] < 0.1
