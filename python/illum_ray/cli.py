"""`illum-ray`: illum renders split into parts on Ray.

    illum-ray render SCENE --spp N --parts P -o OUT.exr [--address ADDRESS]
                     [--illum PATH] [--ship-illum] [--parts-dir DIR] [--working-dir DIR]
                     [--max-retries R] [--cpus-per-part C] [illum render flags...]
    illum-ray sweep SCENE -o DIR --parts P [--reference-spp N] [--reference-depth D]
                    [the same Ray options] [illum sweep flags...]

Every flag illum-ray does not know is passed on to `illum render` (render)
or `illum sweep` (sweep) as it is: --width, --height, --mode, --sampler,
--seed, --max-depth, --shading, --keep-coefficients...
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from typing import List, Optional

from .binary import BinaryNotFound, IllumBinary, resolve_local, ship


def _ray_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--parts", type=int, required=True, help="how many parts (Ray tasks)")
    p.add_argument(
        "--address",
        help="the Ray cluster to join (e.g. 127.0.0.1:6379, or auto); default: "
        "RAY_ADDRESS if set, else a Ray started here for this job",
    )
    p.add_argument(
        "--illum",
        default="illum",
        help="the illum binary: its path on every node (default: illum on PATH); "
        "the driver runs it too, for the merge",
    )
    p.add_argument(
        "--ship-illum",
        action="store_true",
        help="ship the driver's --illum binary to the workers through Ray's object "
        "store instead of finding it on them",
    )
    p.add_argument(
        "--parts-dir",
        help="a folder at the same path on every node and the driver (a shared file "
        "system): the parts are written there instead of coming back as bytes",
    )
    p.add_argument(
        "--working-dir",
        help="a folder shipped to the workers as Ray's runtime_env working_dir; "
        "SCENE is then relative to it (for a cluster without a shared file system)",
    )
    p.add_argument("--max-retries", type=int, default=3, help="retries of a part whose worker dies")
    p.add_argument(
        "--cpus-per-part",
        type=int,
        default=1,
        help="CPUs Ray reserves for a part; illum renders it with as many threads "
        "(unless --threads is passed)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def parser() -> argparse.ArgumentParser:
    # No abbreviations: every flag illum-ray does not know goes on to illum as it is.
    p = argparse.ArgumentParser(
        prog="illum-ray",
        allow_abbrev=False,
        description="Render illum scenes as parts on a Ray cluster and merge them "
        "(bit for bit the one-process render).",
    )
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser(
        "render",
        help="render SCENE in parts and merge them into OUT.exr",
        allow_abbrev=False,
        epilog="Every other flag goes to `illum render` as it is: --mode, --width, --height, "
        "--max-depth, --sampler, --seed, --shading, --threads...",
    )
    r.add_argument("scene")
    r.add_argument("--spp", type=int, required=True, help="samples per pixel of the whole render")
    r.add_argument("-o", "--output", required=True, help="the merged image (.exr; NAME.var.exr and NAME.json beside it)")
    _ray_options(r)
    s = sub.add_parser(
        "sweep",
        help="render the reference `illum sweep` would render, in parts, then run "
        "`illum sweep --reference` with it",
        allow_abbrev=False,
        epilog="Every other flag goes to `illum sweep` as it is: --spp, --modes, --sampler, "
        "--time-budget, --mitsuba-csv, --target-error, --threads...",
    )
    s.add_argument("scene")
    s.add_argument("-o", "--output", required=True, help="the sweep's folder (reference.exr goes there)")
    s.add_argument("--reference-spp", type=int, default=1024)
    s.add_argument("--reference-depth", type=int)
    s.add_argument("--max-depth", default=None, help="the sweep's --max-depth list (also sets the reference's depth)")
    s.add_argument("--width", type=int)
    s.add_argument("--height", type=int)
    s.add_argument("--seed", type=int)
    s.add_argument("--keep-coefficients", action="store_true")
    _ray_options(s)
    return p


def _has_flag(flags: List[str], name: str) -> bool:
    return any(f == name or f.startswith(name + "=") for f in flags)


def _init_ray(args) -> None:
    import ray

    import illum_ray

    # The tasks' code (this package) travels with the job (runtime_env
    # py_modules), so the workers need only Ray, not illum-ray installed.
    runtime_env = {"py_modules": [os.path.dirname(illum_ray.__file__)]}
    if args.working_dir:
        runtime_env["working_dir"] = args.working_dir
    kwargs = {"log_to_driver": False, "logging_level": "WARNING", "runtime_env": runtime_env}
    if args.address is None and not os.environ.get("RAY_ADDRESS"):
        kwargs["include_dashboard"] = False
    ray.init(address=args.address, **kwargs)


def _render_in_parts(args, scene: str, flags: List[str], output: str) -> str:
    """Runs the parts and the merge; the merge's line."""
    from .render import PartsJob, merge

    local_illum = resolve_local(args.illum)
    if args.parts < 1:
        raise SystemExit("illum-ray: --parts must be at least 1")
    if not _has_flag(flags, "--threads"):
        flags = [*flags, "--threads", str(args.cpus_per_part)]
    _init_ray(args)
    binary = ship(local_illum) if args.ship_illum else IllumBinary(args.illum)
    if args.working_dir is None:
        scene = os.path.abspath(scene)
    job = PartsJob(
        binary=binary,
        scene=scene,
        parts=args.parts,
        flags=flags,
        parts_dir=os.path.abspath(args.parts_dir) if args.parts_dir else None,
        max_retries=args.max_retries,
        cpus_per_part=args.cpus_per_part,
        progress=not args.no_progress,
    )
    with tempfile.TemporaryDirectory(prefix="illum-ray-parts-") as local:
        files = job.run(local)
        line = merge(local_illum, files, output)
    per_node = ", ".join(f"{n} on node {node[:12]}" for node, n in sorted(job.nodes.items()))
    return f"{line}\nparts: {per_node}"


def _render(args, extra: List[str]) -> int:
    start = time.monotonic()
    flags = ["--spp", str(args.spp), *extra]
    line = _render_in_parts(args, args.scene, flags, args.output)
    print(line)
    print(f"{args.parts} parts in {time.monotonic() - start:.1f} s (wall, parts and merge)")
    return 0


def _sweep(args, extra: List[str]) -> int:
    import subprocess

    from .sweep import reference_depth, reference_flags, scene_render

    local_illum = resolve_local(args.illum)
    scene_path = os.path.join(args.working_dir, args.scene) if args.working_dir else args.scene
    render = scene_render(local_illum, scene_path)
    depths = [int(d) for d in args.max_depth.split(",")] if args.max_depth else []
    depth = reference_depth(args.reference_depth, depths, render.max_depth)
    flags = reference_flags(
        render, args.reference_spp, depth, args.seed, args.width, args.height, args.keep_coefficients
    )
    os.makedirs(args.output, exist_ok=True)
    reference = os.path.join(args.output, "reference.exr")
    start = time.monotonic()
    print(_render_in_parts(args, args.scene, flags, reference))
    print(f"reference: {args.parts} parts in {time.monotonic() - start:.1f} s")
    cmd = [local_illum, "sweep", scene_path, "-o", args.output, "--reference", reference]
    for name, value in [
        ("--reference-depth", args.reference_depth),
        ("--max-depth", args.max_depth),
        ("--width", args.width),
        ("--height", args.height),
        ("--seed", args.seed),
    ]:
        if value is not None:
            cmd += [name, str(value)]
    if args.keep_coefficients:
        cmd.append("--keep-coefficients")
    return subprocess.run([*cmd, *extra], stdin=subprocess.DEVNULL).returncode


def main(argv: Optional[List[str]] = None) -> int:
    from .render import JobFailed
    from .sweep import PlanError

    args, extra = parser().parse_known_args(argv)
    try:
        if args.command == "render":
            return _render(args, extra)
        return _sweep(args, extra)
    except JobFailed as e:
        print(f"illum-ray: {e}", file=sys.stderr)
        return e.returncode
    except (BinaryNotFound, PlanError) as e:
        print(f"illum-ray: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
