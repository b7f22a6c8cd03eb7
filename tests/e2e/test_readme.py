"""The README's Quick start and every line of its Examples block run verbatim from a folder outside the
checkout (the installed commands, as a user runs them after `pip install .`)."""
from __future__ import annotations

import re
import shlex
import subprocess
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[2] / "README.md"
TEXT = README.read_text()
pytestmark = pytest.mark.e2e


def code_block_after(heading: str) -> list[str]:
    """The lines of the first ```sh block after `heading`."""
    start = TEXT.index(heading)
    block = re.search(r"```sh\n(.*?)```", TEXT[start:], re.S)
    return [ln for ln in block.group(1).splitlines() if ln.strip()]


QUICK_START = code_block_after("## Quick start")
EXAMPLES = code_block_after("Examples:")
ANOTHER_SHELL = "# then, in another shell:"


def run(cmd: str, cwd: Path, timeout_s: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", "-c", cmd], cwd=cwd, capture_output=True, text=True, timeout=timeout_s)


def test_the_blocks_were_found():
    assert QUICK_START[0].startswith("python -m pip install . && ") and len(EXAMPLES) >= 8


def test_quick_start_flies_the_square(tmp_path):
    main_job = QUICK_START[0].split("&&", 1)[1].strip()        # the install is what CI itself just did
    assert main_job == "sitl-mission fly square"
    out = run(main_job, tmp_path)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-3000:]
    assert "IAE" in out.stdout and (tmp_path / "runs").is_dir()


@pytest.mark.parametrize("line", EXAMPLES, ids=[f"example{i}" for i in range(len(EXAMPLES))])
def test_readme_example_runs(line, tmp_path):
    if ANOTHER_SHELL in line:
        first, second = (part.strip() for part in line.split(ANOTHER_SHELL, 1))
        plant = subprocess.Popen(shlex.split(first), cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 text=True)
        try:
            ctrl = run(second, tmp_path)
            p_out, p_err = plant.communicate(timeout=120)
        finally:
            if plant.poll() is None:
                plant.kill()
        assert ctrl.returncode == 0, ctrl.stderr[-3000:]
        assert plant.returncode == 0, p_err[-3000:]
        return
    out = run(line, tmp_path)
    assert out.returncode == 0, f"{line}\n{out.stdout[-2000:]}\n{out.stderr[-3000:]}"
