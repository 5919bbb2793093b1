#!/usr/bin/env python3
"""The Ray half of benches/parts_cost.sh: PARTS parts of SCENE on a local Ray
cluster of one node (one worker) and then of two (tests/ray/test_ray.py's
Cluster: `ray start` on 127.0.0.1, one CPU a node), the wall time of each
`illum-ray render` (parts and merge), and whether each merged EXR is ONE.EXR
byte for byte.

    python3 benches/parts_cost_ray.py ILLUM SCENE ONE.EXR OUTDIR PARTS [illum render flags]
"""

import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "ray"))
from test_ray import Cluster, illum_ray  # noqa: E402


def main() -> int:
    illum, scene, one, outdir, parts, *flags = sys.argv[1:]
    cluster = Cluster()
    try:
        cluster.start(nodes=1)
        for nodes in (1, 2):
            if nodes == 2:
                cluster.add_node()
            out = Path(outdir) / f"ray_{nodes}node.exr"
            cmd = [*illum_ray(), "render", scene, "--parts", parts, "-o", str(out),
                   "--address", cluster.address, "--illum", illum, "--no-progress", *flags]
            start = time.monotonic()
            proc = subprocess.run(cmd, env=cluster.env, stdin=subprocess.DEVNULL,
                                  capture_output=True, text=True, timeout=3600)
            wall = time.monotonic() - start
            if proc.returncode != 0:
                print(proc.stdout, proc.stderr, file=sys.stderr)
                return 1
            same = out.read_bytes() == Path(one).read_bytes()
            print(f"ray, {nodes} node(s) of 1 CPU: {parts} parts and merge, wall {wall:.1f} s; "
                  f"the EXR is the one-process one byte for byte: {same}")
            print("  " + proc.stdout.strip().replace("\n", "\n  "))
    finally:
        cluster.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
