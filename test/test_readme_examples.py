"""Every example in the README runs as written and shows what the README says it shows.

The command lines run as a new user types them: each in a new shell, with no virtual environment on PATH (the
README's first line, `make venv`, builds .venv in the clone's root; the lines call .venv/bin/ themselves). They run
in a folder whose .venv links to the clone's, so that the files they write (domain.png, iiwa14.urdf, out/reproduce)
never replace a user's own in the clone.
Each command line of the README's ```bash blocks, and each ```python block, is listed here with the check of its
output, or (where it cannot run here: a ROS 2 apt install, sudo, another machine) with the test that covers it
instead. A README example missing from both lists fails the test, so a new example needs a check.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
README = REPO / "README.md"
BIN = Path(sys.executable).parent          # armangle-ik, ik_node, armangle-ik-mrj-sim of this environment


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", README.read_text(), flags=re.S | re.M)


def _commands() -> list[str]:
    """Command lines of the bash blocks, without their trailing comments."""
    out = []
    for block in _blocks("bash"):
        for line in block.splitlines():
            cmd = re.split(r"\s{2,}#\s", line, maxsplit=1)[0].strip()
            if cmd and not cmd.startswith("#"):
                out.append(cmd)
    return out


def _env() -> dict[str, str]:
    env = dict(os.environ)             # conftest: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, this session's domain
    env["PATH"] = f"{BIN}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _bare_env() -> dict[str, str]:
    """A new user's shell: no virtual environment active, nothing of this project on PATH or PYTHONPATH."""
    env = dict(os.environ)             # conftest: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, this session's domain
    # a virtual environment's bin only (outside one, BIN is the system's /usr/bin, which make and python3 need)
    venv_bins = {(REPO / ".venv" / "bin").resolve()} | ({BIN.resolve()} if sys.prefix != sys.base_prefix else set())
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                  if p and Path(p).resolve() not in venv_bins)
    for name in ("VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME"):
        env.pop(name, None)
    return env


def _run(cmd: str, cwd: Path = REPO, timeout_s: float = 300.0) -> subprocess.CompletedProcess:
    """One README line, as written, in a new shell (in cwd: the clone's root, or a folder like it)."""
    return subprocess.run(["bash", "-c", cmd], cwd=cwd, env=_bare_env(), capture_output=True, text=True,
                          timeout=timeout_s)


MAKE_VENV = "make venv"
SOLVE = ".venv/bin/armangle-ik solve  --arm paper_sec7_1 --xyz 0.5 0.2 0.7 --quat 0.683 0.683 0 0.259"
SOLVE_JSON = SOLVE + " --config 1 1 1 --json"
DOMAIN = ".venv/bin/armangle-ik domain --arm iiwa14 --xyz 0.4 0.2 0.6 --rpy 180 0 0 --plot domain.png"
URDF = ".venv/bin/armangle-ik urdf   --arm iiwa14 --base-xyz 0 0 0.8 --tool-xyz 0 0 0.12 > iiwa14.urdf"
REPRODUCE = ".venv/bin/armangle-ik reproduce"
SEND_POSE = ".venv/bin/armangle-ik send-pose 0.4 0.2 0.6 --rpy 180 0 0"
SEND_PATH = ".venv/bin/armangle-ik send-path --circle eq54"
SLCAN_SIM = ".venv/bin/armangle-ik-mrj-sim --slcan-link /tmp/mrj0 &"
SLCAN_NODE = (".venv/bin/ik_node --ros-args -p can.interface:=slcan -p can.channel:=/tmp/mrj0 "
              "-p simulator.enabled:=false -p auto_enable:=true")
MAKE_DEMO, MAKE_TEST = "make demo", "make test"

RUN_HERE = {MAKE_VENV, SOLVE, SOLVE_JSON, DOMAIN, URDF, REPRODUCE, SEND_POSE, SEND_PATH, SLCAN_SIM, SLCAN_NODE,
            MAKE_DEMO}
COVERED_ELSEWHERE = {
    MAKE_TEST: "this suite is what it runs",
    "ros2 launch armangle_ik_ros armangle_ik.launch.py rviz:=true [params_file:=my.yaml] [namespace:=left_arm]":
        "launch is not on PyPI: test_colcon_layout reads the installed launch file through a stand-in",
    "sudo apt install python3-colcon-common-extensions python3-rosdep": "a ROS 2 apt machine (Ubuntu 24.04)",
    "source /opt/ros/jazzy/setup.bash": "a ROS 2 apt machine",
    "mkdir -p ~/ws/src && cd ~/ws/src && git clone <this repository> armangle_ik_ros && cd ~/ws":
        "test_colcon_layout copies the package into a fresh workspace instead",
    "sudo rosdep init; rosdep update": "a ROS 2 apt machine (rosdep keys: test_package_xml)",
    "rosdep install --from-paths src --ignore-src -y --skip-keys python3-cantools-pip":
        "a ROS 2 apt machine; test_package_xml checks the keys against the imports",
    'python3 -m pip install --user --break-system-packages "cantools>=39" "ruckig>=0.12" "toppra>=0.6"':
        "would change this machine's Python",
    "sudo apt install ros-jazzy-control-msgs":
        "a ROS 2 apt machine; the action tests build a stand-in control_msgs instead (conftest control_msgs_env)",
    "colcon build --packages-select armangle_ik_ros && source install/setup.bash":
        "test_colcon_layout runs colcon build and sources install/setup.sh",
    "ros2 run armangle_ik_ros ik_node --self-test":
        "ros2cli is not on PyPI: test_colcon_layout runs the installed lib/armangle_ik_ros/ik_node --self-test",
    "ros2 launch armangle_ik_ros armangle_ik.launch.py rviz:=true": "as the launch line above",
    "ros2 launch armangle_ik_ros armangle_ik.launch.py": "as the launch line above",
    "export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET ROS_DOMAIN_ID=7":
        "opens discovery to the network, which this project's tests must never do",
    "rviz2 -d install/armangle_ik_ros/share/armangle_ik_ros/rviz/armangle_ik.rviz":
        "needs RViz and a display; test_colcon_layout checks the config is installed and shows the arm",
}


def test_every_readme_command_is_checked_here_or_covered_elsewhere():
    commands = set(_commands())
    assert commands - RUN_HERE - set(COVERED_ELSEWHERE) == set(), "README example without a check"
    assert RUN_HERE | set(COVERED_ELSEWHERE) <= commands, "a check for an example the README no longer has"


def test_python_examples(tmp_path):
    """The README's Python blocks, in order, as one session (the paths block uses the first block's arm)."""
    solve_block, path_block = _blocks("python")
    proc = subprocess.run([sys.executable, "-c", solve_block + path_block], cwd=tmp_path, env=_env(),
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == ["OK (1, 1, 1) True", "True (1, 1, 1) (1000, 7) 20% of v_max*dt"]


@pytest.fixture(scope="module")
def made_venv():
    """The README's first line, run as written (it builds .venv on a first run; a no-op once make test built it).
    The shells of the other lines then find nothing of this project on PATH: only .venv/bin/ as they write it."""
    assert shutil.which("armangle-ik", path=_bare_env()["PATH"]) is None, "an armangle-ik on the bare PATH"
    out = _run(MAKE_VENV, timeout_s=900)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert (REPO / ".venv" / "bin" / "armangle-ik").is_file()


@pytest.fixture
def like_clone(made_venv, tmp_path):
    """A folder that, for the README's lines, is the clone's root: its .venv is the clone's."""
    (tmp_path / ".venv").symlink_to(REPO / ".venv", target_is_directory=True)
    return tmp_path


def test_solver_cli_examples(like_clone):
    out = _run(SOLVE, like_clone)
    assert out.returncode == 0, out.stderr
    assert "status   OK" in out.stdout and "config   (l2, l4, l6) = (1, 1, 1)" in out.stdout
    # The paper's two disjoint intervals of configuration (1, 1, 1), as the README quotes them.
    assert "domain   [-62.732, -44.659] U [-27.851, 3.461] (deg)" in out.stdout
    fk = re.search(r"FK error (\S+) m, (\S+) rad", out.stdout)
    assert float(fk.group(1)) <= 1e-12 and float(fk.group(2)) <= 1e-12

    out = _run(SOLVE_JSON, like_clone)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert res["ok"] and res["status"] == "OK" and res["config"] == [1, 1, 1] and len(res["q_rad"]) == 7

    out = _run(DOMAIN, like_clone)
    assert out.returncode == 0, out.stderr
    assert "wrote domain.png" in out.stdout and (like_clone / "domain.png").read_bytes()[:4] == b"\x89PNG"
    assert out.stdout.count("config (") == 8                   # every configuration's domain

    out = _run(URDF, like_clone)
    assert out.returncode == 0, out.stderr
    root = ET.parse(like_clone / "iiwa14.urdf").getroot()
    mount = [j for j in root.findall("joint") if j.get("name") == "base_mount"][0]
    tool = [j for j in root.findall("joint") if j.get("name") == "tool_joint"][0]
    assert mount.find("origin").get("xyz") == "0.0 0.0 0.8" and tool.find("origin").get("xyz") == "0.0 0.0 0.12"
    assert [j.get("name") for j in root.findall("joint") if j.get("type") == "revolute"] == \
        [f"iiwa_joint_{i}" for i in range(1, 8)]


def test_reproduce_example(like_clone):
    """As written but with a smaller Sec. 7.4 sphere and without the peers (the full run takes minutes; the
    GUIDE keeps long checks out of the suite)."""
    out = _run(REPRODUCE + " --n 40 --skip-peers", like_clone, timeout_s=600)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert (like_clone / "out" / "reproduce").is_dir() and any((like_clone / "out" / "reproduce").iterdir())


def test_make_demo(made_venv):
    out = _run(MAKE_DEMO, timeout_s=900)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]   # 0 only if every point streamed, no fault
    assert "leaked" not in out.stdout + out.stderr, out.stderr[-3000:]          # nanobind's exit report of Ruckig
    for figure in ("errors.png", "joints.png", "psi_domain.png", "tracking_3d.png"):
        assert (REPO / "out" / "demo" / figure).is_file(), figure


@pytest.fixture
def node_process(tmp_path):
    """`ik_node` in the background on the simulator, as a user would run it before send-pose / send-path."""
    log = tmp_path / "ik_node.log"
    with log.open("w") as fh:
        proc = subprocess.Popen(["ik_node", "--ros-args", "-p", "auto_enable:=true", "-p",
                                 "can.channel:=readme_examples", "-p", "can.watchdog_ms:=500",
                                 "-p", "can.feedback_timeout_cycles:=40"], cwd=tmp_path, env=_env(),
                                stdout=fh, stderr=subprocess.STDOUT, text=True)
        try:
            deadline = time.monotonic() + 60
            while "solver ready" not in log.read_text() and time.monotonic() < deadline and proc.poll() is None:
                time.sleep(0.1)
            assert "solver ready" in log.read_text(), log.read_text()[-3000:]
            yield proc, log
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_send_pose_and_send_path_reach_a_running_node(like_clone, node_process):
    rclpy = pytest.importorskip("rclpy")
    from armangle_ik_ros.node.client import NodeClient, wait_for

    proc, log = node_process
    context = rclpy.context.Context()
    rclpy.init(context=context)
    client = NodeClient("armangle_ik_readme_watcher", context=context)
    try:
        assert wait_for(lambda: client.latest_q() is not None, 20.0)
        out = _run(SEND_POSE, like_clone, timeout_s=60)
        assert out.returncode == 0 and "published pose" in out.stdout, out.stdout + out.stderr
        assert wait_for(lambda: client.n_targets() >= 1, 20.0), log.read_text()[-3000:]
        out = _run(SEND_PATH, like_clone, timeout_s=60)
        assert out.returncode == 0 and "eq54 circle, 1000 points" in out.stdout, out.stdout + out.stderr
        assert wait_for(lambda: len(client.trajectories) >= 1, 60.0), log.read_text()[-3000:]
        assert len(client.trajectories[-1].points) == 1000
        assert wait_for(lambda: "streaming for" in log.read_text(), 10.0), log.read_text()[-3000:]
    finally:
        client.close()
        rclpy.shutdown(context=context)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(20) == 0, log.read_text()[-3000:]
    # nanobind lists every Ruckig object alive at interpreter exit as a leak (~30 lines): the bridge releases them
    assert "leaked" not in log.read_text(), log.read_text()[-3000:]


def test_slcan_two_process_example(like_clone, tmp_path):
    """The two commands as written, with a private pty link instead of /tmp/mrj0 (shared by every user of this
    machine); the node must reach ENABLED through the simulator in the other process."""
    link = str(tmp_path / "mrj0")
    sim_cmd, node_cmd = SLCAN_SIM.replace("/tmp/mrj0", link).rstrip(" &"), SLCAN_NODE.replace("/tmp/mrj0", link)
    sim = subprocess.Popen(["bash", "-c", f"exec {sim_cmd}"], cwd=like_clone, env=_bare_env(), stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    log = tmp_path / "node.log"
    node = None
    try:
        deadline = time.monotonic() + 20
        while not os.path.exists(link) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert os.path.exists(link), "simulator did not create its pty link"
        with log.open("w") as fh:
            node = subprocess.Popen(["bash", "-c", f"exec {node_cmd} -p run_duration_s:=4.0"], cwd=like_clone,
                                    env=_bare_env(), stdout=fh, stderr=subprocess.STDOUT, text=True)
            assert node.wait(60) == 0, log.read_text()[-3000:]
        text = log.read_text()
        # Enabled through the simulator in the other process: the example works. (Staying enabled for the
        # whole run is the slcan link's own benchmark, bench_slcan_link.py: on this shared 2-core machine at
        # load ~4 it has faulted here on a 73 ms feedback gap and on a full pty.)
        assert re.search(r"CAN slcan:\S+; bridge ENABLED", text), text[-3000:]
        assert "DISABLE sent, CAN closed" in text, text[-3000:]
    finally:
        for proc in (node, sim):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
