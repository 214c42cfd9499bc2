"""armangle-ik on arguments that parse but cannot be used: one line on stderr and exit 2, never a traceback.

Each case runs the CLI as a user does (a new process), in a scratch folder since some commands write files. A
solve that fails (INVALID_INPUT, UNREACHABLE, ...) is a result, not a bad argument: it prints its status, exit 1.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
POSE = ["--xyz", "0.4", "0.2", "0.6"]


def _cli(args, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH")) if p)
    return subprocess.run([sys.executable, "-m", "armangle_ik_ros.cli.main", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def _one_line_error(proc: subprocess.CompletedProcess, *words: str) -> str:
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def scratch(tmp_path):
    (tmp_path / "a_folder").mkdir()
    (tmp_path / "a_file").write_text("not a folder\n")
    return tmp_path


BAD_VALUES = [
    (["solve", "--arm", "nosuch", *POSE], ["error: --arm 'nosuch'", "unknown arm preset"]),
    (["domain", "--arm", "nosuch", *POSE], ["error: --arm 'nosuch'", "unknown arm preset"]),
    (["solve", "--arm", "missing.yaml", *POSE], ["error: --arm 'missing.yaml'", "no such file"]),
    (["domain", "--arm", "missing.yaml", *POSE], ["error: --arm 'missing.yaml'", "no such file"]),
    (["solve", *POSE, "--quat", "0", "0", "0", "0"], ["error: --quat is zero"]),
    (["domain", *POSE, "--quat", "0", "0", "0", "0"], ["error: --quat is zero"]),
    (["solve", *POSE, "--quat", "nan", "0", "0", "1"], ["error: --quat is not finite", "nan"]),
    (["domain", *POSE, "--quat", "0", "inf", "0", "1"], ["error: --quat is not finite", "inf"]),
    (["domain", *POSE, "--plot", "a_folder"], ["error: --plot 'a_folder' is a directory"]),
    (["solve", *POSE, "--config", "2", "1", "1"], ["error: --config must be three values, each +1 or -1", "[2, 1, 1]"]),
    (["domain", *POSE, "--config", "1", "1", "3"], ["error: --config must be", "[1, 1, 3]"]),
    (["solve", "--xyz", "nan", "0.2", "0.6"], ["error: --xyz is not finite", "nan"]),
    (["domain", *POSE, "--rpy", "0", "inf", "0"], ["error: --rpy is not finite", "inf"]),
    (["send-path", "--circle", "eq54", "--rate-hz", "nan"], ["send-path: --rate-hz must be finite and >= 0", "nan"]),
    (["send-pose", "0.4", "nan", "0.6"], ["send-pose: the pose is not finite", "nan"]),
    (["reproduce", "--out", "a_file", "--n", "1", "--skip-peers"], ["reproduce: --out 'a_file'", "is a file"]),
    (["reproduce", "--seed", "-1", "--n", "1", "--skip-peers"], ["reproduce: --seed must be >= 0", "-1"]),
]


@pytest.mark.parametrize(("args", "words"), BAD_VALUES, ids=[" ".join(args) for args, _ in BAD_VALUES])
def test_a_bad_argument_value_is_one_error_line_and_exit_2(scratch, args, words):
    proc = _cli(args, scratch)
    _one_line_error(proc, *words)
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    assert sorted(p.name for p in scratch.iterdir()) == ["a_file", "a_folder"]   # nothing written
    assert (scratch / "a_file").read_text() == "not a folder\n"


def test_a_malformed_arm_yaml_is_one_error_line(scratch):
    (scratch / "broken.yaml").write_text("links_m: [\n")
    proc = _cli(["solve", "--arm", "broken.yaml", *POSE], scratch)
    _one_line_error(proc, "error: --arm 'broken.yaml'", "not valid YAML")
    assert proc.returncode == 2
    proc = _cli(["urdf", "--arm", "broken.yaml"], scratch)      # the node's parameter path (load_arm)
    _one_line_error(proc, "error: parameter 'arm'", "not valid YAML")
    assert proc.returncode == 2


@pytest.mark.parametrize(("quat", "norm"), [(["0", "0", "0", "2"], "2"),
                                            (["1e300", "1e300", "0", "0"], "1.41421356e+300")])
def test_a_non_unit_quaternion_is_normalized_with_a_warning_as_the_node_does(scratch, quat, norm):
    proc = _cli(["solve", *POSE, "--quat", *quat], scratch)
    line = _one_line_error(proc, "warning: --quat has norm", norm, "normalized")
    assert line == f"warning: --quat has norm {norm}; normalized"
    assert proc.returncode == 0 and "status   OK" in proc.stdout, proc.stdout
    if norm != "2":   # the overflow-free norm: the same pose as (1, 1, 0, 0), not the identity rotation
        same = _cli(["solve", *POSE, "--quat", "1", "1", "0", "0"], scratch)
        assert same.returncode == 0 and same.stdout == proc.stdout


def test_the_readme_quotes_the_warning_of_its_own_example(scratch):
    proc = _cli(["solve", "--arm", "paper_sec7_1", "--xyz", "0.5", "0.2", "0.7", "--quat", "0.683", "0.683", "0",
                 "0.259"], scratch)
    assert proc.returncode == 0
    readme = " ".join((REPO / "README.md").read_text().split())
    assert f"`{_one_line_error(proc, 'warning: --quat has norm')}`" in readme


def test_a_unit_quaternion_gets_no_warning(scratch):
    proc = _cli(["solve", *POSE, "--quat", "0", "0", "0.6", "0.8"], scratch)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr


def test_a_failed_solve_still_prints_its_status_and_exits_1(scratch):
    """A pose out of reach is a result (its status), not a bad flag value (a NaN --xyz is one, exit 2 above)."""
    proc = _cli(["solve", "--xyz", "3.0", "0.2", "0.6"], scratch)
    assert proc.returncode == 1 and "status   UNREACHABLE" in proc.stdout, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
