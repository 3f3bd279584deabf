"""The README's Python examples run as written."""

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


@pytest.mark.parametrize("code", BLOCKS, ids=[f"block{i}" for i in range(len(BLOCKS))])
def test_readme_example_runs(code, capsys):
    namespace: dict = {}
    exec(compile(code, str(README), "exec"), namespace)
    if "kabsch" in namespace:  # the registration recipe: it must actually register
        assert "angle to Kabsch" in capsys.readouterr().out
        import torch

        import quatbatch as qb

        cos = ((qb.to_matrix(namespace["q"].detach()).T @ namespace["kabsch"]).trace() - 1) / 2
        assert torch.arccos(cos.clamp(-1, 1)).item() < 1e-3
