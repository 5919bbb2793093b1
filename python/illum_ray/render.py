"""The parts of a render as Ray tasks, and their merge.

Each part K of P is one task that runs `illum render SCENE --part K/P -o
PART.npz FLAGS...` and returns the part file's bytes (through the object
store), or, with `parts_dir`, writes it into that folder (the same path on
every node and on the driver: a shared file system) and returns its path.
A part is a pure function of its range, so a task run twice (a retry) gives
the same file, and the merged image is the one-process render's bit for bit
whatever ran where.

Faults:
- a worker that dies (killed, its node lost) is Ray's system failure: the
  task is retried, up to `max_retries` times;
- illum killed by a signal (out of memory, a node shutting down) raises
  `IllumKilled`, which is retried too (`retry_exceptions=[IllumKilled]`);
- illum exiting with an error status (a scene or flag error: the same on
  every node and every try) raises `SceneError`, never retried; the driver
  cancels the other parts and reports illum's own message.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence

import ray

from .binary import IllumBinary


class SceneError(Exception):
    """illum exited with an error status for part `part`: its stderr says why."""

    def __init__(self, part: str, returncode: int, stderr: str):
        super().__init__(part, returncode, stderr)
        self.part = part
        self.returncode = returncode
        self.stderr = stderr

    def __str__(self) -> str:
        return f"part {self.part}: illum exited with status {self.returncode}:\n{self.stderr}"


class IllumKilled(Exception):
    """illum was killed by a signal (retried: not the scene's fault)."""


class JobFailed(Exception):
    """The job cannot finish: a part failed for good; the message says why."""

    def __init__(self, message: str, returncode: int = 1):
        super().__init__(message)
        self.returncode = returncode


def _load_prctl():
    """libc's prctl, looked up once here in the parent (so that the forked
    child, which may not take locks, only calls it), or None off Linux."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes

        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


_PRCTL = _load_prctl()
_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """In the illum child: be killed when the worker that started it dies
    (Linux's PR_SET_PDEATHSIG), so a killed worker leaves no render running."""
    _PRCTL(_PR_SET_PDEATHSIG, signal.SIGKILL)


def render_part(
    binary: IllumBinary,
    scene: str,
    k: int,
    parts: int,
    flags: Sequence[str],
    parts_dir: Optional[str],
):
    """Task body: part `k` of `parts`; the part file's bytes, or its path in
    `parts_dir`, and the id of the Ray node that rendered it."""
    exe = binary.on_worker()
    with tempfile.TemporaryDirectory(prefix="illum-part-") as tmp:
        folder = parts_dir if parts_dir else tmp
        out = os.path.join(folder, f"part-{k:05d}-of-{parts:05d}.npz")
        cmd = [exe, "render", scene, "--part", f"{k}/{parts}", "-o", out, *flags]
        proc = subprocess.run(
            cmd,
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            preexec_fn=_die_with_parent if _PRCTL is not None else None,
        )
        if proc.returncode < 0:
            raise IllumKilled(f"part {k}/{parts}: illum killed by signal {-proc.returncode}")
        if proc.returncode != 0:
            raise SceneError(f"{k}/{parts}", proc.returncode, proc.stderr.strip())
        node = ray.get_runtime_context().get_node_id()
        if parts_dir:
            return out, node
        with open(out, "rb") as f:
            return f.read(), node


_remote_part = ray.remote(render_part)


def _scene_error_of(error: BaseException) -> Optional[SceneError]:
    """The SceneError a task raised, from what `ray.get` raised."""
    if isinstance(error, SceneError):
        return error
    cause = getattr(error, "cause", None)
    return cause if isinstance(cause, SceneError) else None


@dataclass
class PartsJob:
    """One render as `parts` parts (see the module documentation)."""

    binary: IllumBinary
    scene: str
    parts: int
    flags: List[str]
    parts_dir: Optional[str] = None
    max_retries: int = 3
    cpus_per_part: float = 1
    progress: bool = True
    nodes: Dict[str, int] = field(default_factory=dict)

    def run(self, local_dir: str) -> List[str]:
        """Runs every part; the part files' paths on the driver (written into
        `local_dir` when they come back as bytes), and fills `nodes` (how many
        parts each Ray node rendered). Raises JobFailed."""
        from tqdm import tqdm

        task = _remote_part.options(
            num_cpus=self.cpus_per_part,
            max_retries=self.max_retries,
            retry_exceptions=[IllumKilled],
        )
        refs: Dict[object, int] = {
            task.remote(self.binary, self.scene, k, self.parts, self.flags, self.parts_dir): k
            for k in range(1, self.parts + 1)
        }
        pending = list(refs)
        paths: Dict[int, str] = {}
        with tqdm(
            total=self.parts,
            unit="part",
            desc="parts",
            file=sys.stderr,
            disable=not self.progress,
        ) as bar:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    k = refs[ref]
                    try:
                        result = ray.get(ref)
                    except Exception as e:  # noqa: BLE001: every failure stops the job
                        for other in pending:
                            ray.cancel(other, force=True)
                        scene_error = _scene_error_of(e)
                        if scene_error is not None:
                            raise JobFailed(
                                f"part {scene_error.part} failed:\n{scene_error.stderr}",
                                scene_error.returncode,
                            ) from None
                        raise JobFailed(
                            f"part {k}/{self.parts} failed after {self.max_retries} retries: "
                            f"{type(e).__name__}: {str(e).strip().splitlines()[0] if str(e).strip() else ''}"
                        ) from None
                    result, node = result
                    self.nodes[node] = self.nodes.get(node, 0) + 1
                    if isinstance(result, bytes):
                        path = os.path.join(local_dir, f"part-{k:05d}-of-{self.parts:05d}.npz")
                        with open(path, "wb") as f:
                            f.write(result)
                        result = path
                    paths[k] = result
                    bar.update(1)
        return [paths[k] for k in sorted(paths)]


def merge(illum: str, part_files: Sequence[str], output: str) -> str:
    """`illum merge PART... -o OUTPUT` on the driver; its stdout line.
    Raises JobFailed with illum's message when it refuses."""
    proc = subprocess.run(
        [illum, "merge", *part_files, "-o", output],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        raise JobFailed(f"illum merge failed:\n{proc.stderr.strip()}", proc.returncode or 1)
    return proc.stdout.strip()
