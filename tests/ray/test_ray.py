#!/usr/bin/env python3
"""illum-ray on a real two-node Ray cluster on this machine (issue 16).

Starts a Ray head and a second node (`ray start --head --node-ip-address
127.0.0.1` and `ray start --address 127.0.0.1:PORT`, one CPU each, their own
temporary folder, token authentication with a token made for the run), then:

1. a 16-part render of scenes/cornell.toml (64², 64 spp, global mode) on the
   cluster equals the one-process `illum render`, byte for byte, and both
   nodes rendered parts;
2. the same at 1024 spp with the binary shipped through the object store
   (--ship-illum), while the test SIGKILLs the Ray worker running one part:
   Ray retries that part and the image is still the one-process one;
3. a scene error stops the job with illum's message and exit status 1, no
   Python traceback;
4. `illum-ray sweep` renders the sweep's reference in 16 parts, byte for
   byte the one `illum sweep` renders itself, and the sweep reads its spp
   and noise from the merge's reference.json.

The cluster is always stopped (finally): every process whose command line
names this run's temporary folder, and their descendants, by pid (not `ray
stop`, which would stop any other Ray on the machine). Every wait has a
timeout. Needs `illum-ray` on PATH (pip install ./python) and the illum
binary (ILLUM, default target/release/illum). Prints `ray: N passed, M
failed` and exits non-zero on a failure.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, Dict, List, Optional, Tuple

ROOT = Path(__file__).resolve().parents[2]
ILLUM = Path(os.environ.get("ILLUM", ROOT / "target" / "release" / "illum")).resolve()
SCENE = ROOT / "scenes" / "cornell.toml"
SIZE = "64"
PARTS = 16


def illum_ray() -> List[str]:
    found = shutil.which("illum-ray")
    return [found] if found else [sys.executable, "-m", "illum_ray.cli"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def processes() -> Dict[int, Tuple[int, str]]:
    """pid -> (parent pid, command line) of every process."""
    out = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/cmdline", "rb") as f:
                cmd = f.read().replace(b"\0", b" ").decode(errors="replace").strip()
            with open(f"/proc/{d}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        out[int(d)] = (ppid, cmd)
    return out


class Cluster:
    """A two-node Ray cluster on 127.0.0.1, its processes marked by `root`."""

    def __init__(self) -> None:
        self.root = tempfile.mkdtemp(prefix="irt-", dir="/tmp")  # short: socket paths
        self.port = free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.env = dict(os.environ)
        self.env.update(
            RAY_AUTH_MODE="token",
            RAY_AUTH_TOKEN=secrets.token_hex(32),
            RAY_USAGE_STATS_ENABLED="0",
        )

    def ray(self, *args: str, timeout: float = 180) -> None:
        proc = subprocess.run(
            ["ray", *args],
            env=self.env,
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
        if proc.returncode != 0:
            raise AssertionError(f"ray {' '.join(args)} failed:\n{proc.stdout}\n{proc.stderr}")

    COMMON = ["--node-ip-address", "127.0.0.1", "--num-cpus", "1", "--disable-usage-stats"]

    def start(self, nodes: int = 2) -> None:
        """The head, then nodes − 1 more (`add_node`), one CPU each."""
        self.nodes = 1
        self.ray(
            "start", "--head", "--port", str(self.port), "--include-dashboard=false",
            "--temp-dir", os.path.join(self.root, "head"), *self.COMMON,
        )
        self.wait_for_nodes(1, timeout=120)
        for _ in range(nodes - 1):
            self.add_node()

    def add_node(self) -> None:
        """One more raylet joining the head (a real second node on this machine)."""
        self.nodes += 1
        self.ray(
            "start", "--address", self.address,
            "--temp-dir", os.path.join(self.root, f"node{self.nodes}"), *self.COMMON,
        )
        self.wait_for_nodes(self.nodes, timeout=120)

    def wait_for_nodes(self, n: int, timeout: float) -> None:
        probe = (
            "import ray; ray.init(address=%r, logging_level='ERROR', log_to_driver=False); "
            "print(sum(1 for x in ray.nodes() if x['Alive']))" % self.address
        )
        deadline = time.monotonic() + timeout
        alive = "?"
        while time.monotonic() < deadline:
            proc = subprocess.run(
                [sys.executable, "-c", probe], env=self.env, stdin=subprocess.DEVNULL,
                capture_output=True, text=True, timeout=120,
            )
            alive = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else proc.stderr[-500:]
            if alive == str(n):
                return
            time.sleep(1)
        raise AssertionError(f"the cluster has {alive} live nodes after {timeout} s, not {n}")

    def stop(self) -> None:
        """SIGTERM, then SIGKILL, every process of this cluster and its
        descendants; removes the temporary folder."""
        for sig, wait in ((signal.SIGTERM, 10.0), (signal.SIGKILL, 10.0)):
            tree = self.tree()
            for pid in tree:
                try:
                    os.kill(pid, sig)
                except OSError:
                    pass
            deadline = time.monotonic() + wait
            while time.monotonic() < deadline and self.tree(live_only=True):
                time.sleep(0.2)
        shutil.rmtree(self.root, ignore_errors=True)

    def tree(self, live_only: bool = False) -> List[int]:
        procs = processes()
        if live_only:
            procs = {p: v for p, v in procs.items() if not _zombie(p)}
        tree = {p for p, (_, cmd) in procs.items() if self.root in cmd and p != os.getpid()}
        grew = True
        while grew:
            grew = False
            for p, (pp, _) in procs.items():
                if pp in tree and p not in tree:
                    tree.add(p)
                    grew = True
        return sorted(tree)


def _zombie(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


def render_one_process(out: Path, spp: str) -> bytes:
    subprocess.run(
        [str(ILLUM), "render", str(SCENE), "--mode", "global", "--width", SIZE, "--height", SIZE,
         "--spp", spp, "-o", str(out)],
        check=True, stdin=subprocess.DEVNULL, capture_output=True, timeout=300,
    )
    return out.read_bytes()


def ray_render(cluster: Cluster, out: Path, spp: str, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [*illum_ray(), "render", str(SCENE), "--spp", spp, "--parts", str(PARTS),
         "-o", str(out), "--address", cluster.address, "--illum", str(ILLUM),
         "--mode", "global", "--width", SIZE, "--height", SIZE, "--no-progress", *extra],
        env=cluster.env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True,
    )


def finish(proc: subprocess.Popen, timeout: float = 300) -> Tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate(timeout=30)
        raise AssertionError(f"illum-ray still running after {timeout} s:\n{out}\n{err}")
    return proc.returncode, out, err


def test_sixteen_parts_on_two_nodes_are_the_one_process_render(cluster: Cluster, tmp: Path) -> None:
    one = render_one_process(tmp / "one.exr", "64")
    code, out, err = finish(ray_render(cluster, tmp / "ray.exr", "64"))
    assert code == 0, f"exit {code}:\n{out}\n{err}"
    assert (tmp / "ray.exr").read_bytes() == one, "the merged EXR differs from the one-process render"
    nodes = re.findall(r"(\d+) on node (\w+)", out)
    assert sum(int(n) for n, _ in nodes) == PARTS, out
    assert len(nodes) == 2, f"the parts ran on {len(nodes)} node(s), not 2:\n{out}"
    print(f"  16 parts, 64 spp: the EXR is the one-process one byte for byte; {out.splitlines()[-2]}")


def test_a_killed_worker_is_retried_and_the_image_is_the_same(cluster: Cluster, tmp: Path) -> None:
    one = render_one_process(tmp / "one1024.exr", "1024")
    proc = ray_render(cluster, tmp / "killed.exr", "1024", "--ship-illum")
    killed: Optional[str] = None
    deadline = time.monotonic() + 240
    while killed is None and proc.poll() is None and time.monotonic() < deadline:
        procs = processes()
        for pid, (ppid, cmd) in procs.items():
            parent = procs.get(ppid, (0, ""))[1]
            if " render " in cmd and " --part " in cmd and parent.startswith("ray::"):
                os.kill(ppid, signal.SIGKILL)  # the Ray worker running this part
                part = re.search(r"--part (\S+)", cmd)
                killed = f"worker {ppid} ({parent.split()[0]}) running part {part[1] if part else '?'}"
                break
        time.sleep(0.02)
    code, out, err = finish(proc)
    assert killed is not None, f"no part was seen running to kill (exit {code}):\n{out}\n{err}"
    assert code == 0, f"after killing {killed}: exit {code}:\n{out}\n{err}"
    assert (tmp / "killed.exr").read_bytes() == one, "the image after the retry differs"
    print(f"  1024 spp, binary shipped: killed {killed}; Ray retried it, the EXR is the one-process one")


def test_a_scene_error_stops_the_job_with_illums_message(cluster: Cluster, tmp: Path) -> None:
    bad = tmp / "bad.toml"
    bad.write_text("[render]\nwidth = 0\n")
    proc = subprocess.Popen(
        [*illum_ray(), "render", str(bad), "--spp", "64", "--parts", "4", "-o", str(tmp / "bad.exr"),
         "--address", cluster.address, "--illum", str(ILLUM), "--no-progress"],
        env=cluster.env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True,
    )
    code, out, err = finish(proc, timeout=180)
    assert code == 1, f"exit {code}:\n{out}\n{err}"
    assert re.search(r"illum-ray: part \d/4 failed:\nerror: .*bad\.toml:2: render\.width: must be ≥ 1, got 0", err), err
    assert "Traceback" not in err, err
    assert not (tmp / "bad.exr").exists()
    print("  a scene error: exit 1 with illum's message, no traceback")


def test_a_sweeps_reference_in_parts_is_the_one_the_sweep_renders(cluster: Cluster, tmp: Path) -> None:
    flags = ["--width", "32", "--height", "32", "--spp", "1,2", "--modes", "local,global",
             "--reference-spp", "256"]
    own = tmp / "sweep_own"
    subprocess.run(
        [str(ILLUM), "sweep", str(SCENE), "-o", str(own), *flags],
        check=True, stdin=subprocess.DEVNULL, capture_output=True, timeout=300,
    )
    parted = tmp / "sweep_ray"
    proc = subprocess.Popen(
        [*illum_ray(), "sweep", str(SCENE), "-o", str(parted), "--parts", str(PARTS),
         "--address", cluster.address, "--illum", str(ILLUM), "--no-progress", *flags],
        env=cluster.env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True,
    )
    code, out, err = finish(proc)
    assert code == 0, f"exit {code}:\n{out}\n{err}"
    ref = (parted / "reference.exr").read_bytes()
    assert ref == (own / "reference.exr").read_bytes(), "the parts' reference is not the sweep's own"
    report = json.loads((parted / "sweep.json").read_text())
    assert report["reference"]["spp"] == 256 and report["reference"]["rendered"] is False, report["reference"]
    assert report["reference_check"]["verified"] is True, report["reference_check"]
    print("  illum-ray sweep: the 16-part reference is the sweep's own byte for byte; the sweep read its spp and noise")


def main() -> int:
    if not ILLUM.is_file():
        print(f"ray: the illum binary {ILLUM} is missing (cargo build --release)", file=sys.stderr)
        return 1
    tests: List[Callable[[Cluster, Path], None]] = [
        test_sixteen_parts_on_two_nodes_are_the_one_process_render,
        test_a_killed_worker_is_retried_and_the_image_is_the_same,
        test_a_scene_error_stops_the_job_with_illums_message,
        test_a_sweeps_reference_in_parts_is_the_one_the_sweep_renders,
    ]
    passed = failed = 0
    cluster = Cluster()
    start = time.monotonic()
    try:
        cluster.start()
        print(f"ray: two nodes up at {cluster.address} in {time.monotonic() - start:.1f} s")
        with tempfile.TemporaryDirectory(prefix="illum-ray-test-") as tmp:
            for test in tests:
                t0 = time.monotonic()
                try:
                    test(cluster, Path(tmp))
                    passed += 1
                    print(f"ok     {test.__name__} ({time.monotonic() - t0:.1f} s)")
                except Exception as e:  # noqa: BLE001: report each test's failure and go on
                    failed += 1
                    print(f"FAILED {test.__name__}: {e}")
    except Exception as e:  # noqa: BLE001: the cluster did not start
        failed = len(tests) - passed
        print(f"FAILED: the cluster: {e}")
    finally:
        cluster.stop()
    print(f"ray: {passed} passed, {failed} failed")
    return 0 if failed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
