"""Where the workers find the `illum` binary.

Two ways, both of which run unchanged on a laptop (`ray.init()`), an existing
cluster (`--address`), a Slurm allocation or KubeRay:

- a path on the workers (`--illum PATH`, default `illum` on their PATH): the
  same path on every node, as a shared file system or an image gives it;
- shipped with the job (`--ship-illum`): the driver reads its own binary
  (the one `--illum` names here), puts its bytes in Ray's object store once,
  and each worker writes them to a file of its node's temporary folder named
  by their SHA-256 (written once per node, atomically: a temporary name, then
  a rename), then runs that file.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from dataclasses import dataclass
from typing import Optional


class BinaryNotFound(Exception):
    """The `illum` binary named is not on this machine."""


def resolve_local(path: str) -> str:
    """The absolute path of `path` here: as given if it names a file, else
    looked up on PATH; BinaryNotFound with what to do otherwise."""
    if os.sep in path or os.path.isfile(path):
        if not os.path.isfile(path):
            raise BinaryNotFound(f"illum binary not found: {path}")
        return os.path.abspath(path)
    found = shutil.which(path)
    if found is None:
        raise BinaryNotFound(
            f"illum binary {path!r} is not on PATH; pass --illum PATH "
            "(e.g. target/release/illum after `cargo build --release`)"
        )
    return found


@dataclass(frozen=True)
class Shipped:
    """A binary in the object store: the reference to its bytes, and their
    SHA-256 (the file name on the workers)."""

    ref: object
    sha256: str


@dataclass(frozen=True)
class IllumBinary:
    """What a task needs to find `illum`: a path on the workers, or a
    shipped binary (then `path` is unused there)."""

    path: str
    shipped: Optional[Shipped] = None

    def on_worker(self) -> str:
        """The binary's path on this worker (writes a shipped one once)."""
        if self.shipped is None:
            return self.path
        import ray

        folder = os.path.join(tempfile.gettempdir(), "illum-ray-bin")
        target = os.path.join(folder, f"illum-{self.shipped.sha256[:16]}")
        if os.path.isfile(target):
            return target
        os.makedirs(folder, exist_ok=True)
        data = ray.get(self.shipped.ref)
        if hashlib.sha256(data).hexdigest() != self.shipped.sha256:
            raise RuntimeError("the shipped illum binary arrived corrupted")
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".illum-")
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o755)
        os.replace(tmp, target)
        return target


def ship(local_path: str) -> IllumBinary:
    """The binary at `local_path` (on the driver) put in the object store."""
    import ray

    with open(local_path, "rb") as f:
        data = f.read()
    digest = hashlib.sha256(data).hexdigest()
    return IllumBinary(path=local_path, shipped=Shipped(ray.put(data), digest))
