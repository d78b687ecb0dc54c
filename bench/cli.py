"""Benchmark: how fast ``gcs`` answers: start-up, ``--help``, a parameter read.

Prints ``bench: NAME = VALUE UNIT`` lines (``--json``: one JSON object):

    cli_help_s                  `gcs --help`, process start to exit (median of --repeats)
    param_get_cli_s             `gcs --connect EP params get FOPID_KP --json` against a
                                running lockstep fwsim, process start to exit (median)
    param_get_cli_concurrent_s  the same, --concurrent processes started at once: the
                                median wall of one of them (the issue: 20 users, 11 s each)
    cli_import_s                `import ground_station.cli` + building the parser, in a
                                fresh interpreter (its own clock: no process start)

``--before REV`` runs the same commands, interleaved, on the tree of git revision REV
(``git archive``; same interpreter and packages) and adds ``*_before_s`` and
``*_speedup`` (before / now) for each figure: the ratio is what counts on a shared box.

Targets (issue 18): cli_help_s <= 0.3 s, param_get_cli_s <= 0.5 s.
Run: ``.venv/bin/python bench/cli.py [--json] [--before 246e398] [--repeats 7]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _figures import report  # noqa: E402  (bench/ is not a package)

ROOT = Path(__file__).resolve().parent.parent
_IMPORT = ("import time; t = time.perf_counter(); import ground_station.cli as c; "
           "c.build_parser(); print(time.perf_counter() - t)")


class Tree:
    """A source tree to run ``gcs`` from: this checkout, or an old revision's files."""

    def __init__(self, root: Path, env: dict[str, str] | None = None) -> None:
        self.root = root
        self.env = {**os.environ, **(env or {})}

    def run(self, args: list[str], timeout: float = 120) -> float:
        """Wall seconds of ``python -m ground_station.cli ARGS`` (exit 0 required)."""
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "ground_station.cli", *args],
                              cwd=self.root, env=self.env, capture_output=True, text=True,
                              timeout=timeout)
        wall = time.perf_counter() - t0
        if done.returncode != 0:
            raise RuntimeError(f"gcs {' '.join(args)} in {self.root}: exit {done.returncode}: "
                               f"{done.stderr[-1000:]}")
        return wall

    def import_s(self) -> float:
        done = subprocess.run([sys.executable, "-c", _IMPORT], cwd=self.root, env=self.env,
                              capture_output=True, text=True, timeout=120, check=True)
        return float(done.stdout.strip())

    def concurrent(self, args: list[str], n: int) -> float:
        """Median wall of one of ``n`` ``gcs ARGS`` processes started together."""
        t0 = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-m", "ground_station.cli", *args],
                                  cwd=self.root, env=self.env, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, text=True) for _ in range(n)]
        walls = []
        for p in procs:
            _, err = p.communicate(timeout=300)
            walls.append(time.perf_counter() - t0)
            if p.returncode != 0:
                raise RuntimeError(f"concurrent gcs {' '.join(args)}: {err[-1000:]}")
        return statistics.median(walls)


def _old_tree(rev: str, folder: Path) -> Tree:
    """The files of revision ``rev`` under ``folder``, with a private numba cache folder."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", rev],
                             capture_output=True, check=True).stdout
    tar_path = folder / "tree.tar"
    tar_path.write_bytes(archive)
    with tarfile.open(tar_path) as tar:
        tar.extractall(folder / "tree", filter="data")
    # the old tree must not touch the shared kernel cache (it prunes other folders)
    return Tree(folder / "tree", {"NUMBA_CACHE_DIR": str(folder / "numba")})


def measure(trees: dict[str, Tree], endpoint: str, repeats: int, concurrent: int) -> dict:
    """Median figures per tree (runs interleaved over the trees, so load hits all alike)."""
    get = ["--connect", endpoint, "params", "get", "FOPID_KP", "--json"]
    samples: dict[str, dict[str, list[float]]] = {
        name: {"cli_help_s": [], "param_get_cli_s": [], "cli_import_s": []} for name in trees}
    for tree in trees.values():  # warm-up: .pyc files, page cache
        tree.run(["--help"])
        tree.run(get)
    for _ in range(repeats):
        for name, tree in trees.items():
            samples[name]["cli_help_s"].append(tree.run(["--help"]))
            samples[name]["param_get_cli_s"].append(tree.run(get))
            samples[name]["cli_import_s"].append(tree.import_s())
    out = {name: {k: statistics.median(v) for k, v in s.items()} for name, s in samples.items()}
    if concurrent > 0:
        for name, tree in trees.items():
            out[name]["param_get_cli_concurrent_s"] = tree.concurrent(get, concurrent)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--repeats", type=int, default=7, help="runs per figure (median)")
    ap.add_argument("--concurrent", type=int, default=20,
                    help="parameter reads started at once (0: skip)")
    ap.add_argument("--before", metavar="REV", help="also measure git revision REV, side by side")
    args = ap.parse_args(argv)
    from ground_station.embedded import spawn_fwsim

    load_start = os.getloadavg()[0]

    with tempfile.TemporaryDirectory(prefix="bench-cli-") as tmp:
        trees = {"now": Tree(ROOT)}
        if args.before:
            (Path(tmp) / "before").mkdir()
            trees["before"] = _old_tree(args.before, Path(tmp) / "before")
        fw = spawn_fwsim(sysid=1, state_dir=Path(tmp) / "fw")
        try:
            res = measure(trees, fw.endpoint, args.repeats, args.concurrent)
        finally:
            fw.stop()
    fig = {name: (value, "s") for name, value in res["now"].items()}
    if "before" in res:
        for name, value in res["before"].items():
            base = name[:-2]  # without the _s
            fig[f"{base}_before_s"] = (value, "s")
            fig[f"{base}_speedup"] = (value / res["now"][name], "x")
    # the box is shared: absolute figures come with the load they were measured under
    fig["load_avg_start"] = (load_start, "")
    fig["load_avg_end"] = (os.getloadavg()[0], "")
    report(fig, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
