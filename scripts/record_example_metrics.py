"""Record the shipped examples' result.json figures under MKL's reproducible mode (CNR).

Each example runs in its own process with ``MKL_CBWR=AUTO`` and ``MKL_DYNAMIC=FALSE`` (PARDISO's
threaded factorization is then bitwise repeatable, docs: README "Dependencies"), through
``stressform run --no-verify`` (the suite's regression runs; the command line, because the code it records,
c1a197e, has no Python API: run it from a worktree of that commit), and the demo's four method cases also
with their solid check. Writes ``tests/data/example_metrics.json``, which
``tests/test_examples.py`` compares the API's runs with (1e-9 relative; the suite runs in CNR mode).

    python scripts/record_example_metrics.py [NAME ...]
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "src" / "stressform" / "examples"
OUT = REPO / "tests" / "data" / "example_metrics.json"
#: Examples the suite runs (local mesh, under a few minutes); tests/test_examples.py SLOW_EXAMPLES.
SLOW = {"engrave-catenoid", "engrave-dome", "engrave-iwp", "engrave-chair"}
#: Examples that did not repeat even in CNR mode: their solid is tetrahedralized by fTetWild, which
#: was not deterministic; their [check] tables carry the measured spread instead. fTetWild's mesh
#: repeats since issue 22, item 6 (fixed seed, one thread, a fresh process); truss-bridge (local
#: mesh, 25 s) was then recorded from that commit's code, not c1a197e's. The others read shared
#: meshes and take minutes (bench/bench_example_checks.py): not yet recorded.
NOT_REPEATABLE = {"arora-bridge", "arora-engine-bracket", "arora-top-pylon", "shared-cow",
                  "shared-fandisk", "shared-rocker-arm"}
#: Demo cases whose verified figures are recorded too.
VERIFIED = ("bracelet", "shelf-small", "engrave-plate", "truss-bar-coarse")
CNR_ENV = {"MKL_CBWR": "AUTO", "MKL_DYNAMIC": "FALSE"}
#: result.json blocks whose numbers are recorded.
BLOCKS = ("metrics", "initial", "final")


def small_examples() -> list[str]:
    import tomllib

    names = []
    for p in sorted(EXAMPLES.glob("*.toml")):
        with open(p, "rb") as fh:
            mesh = tomllib.load(fh)["geometry"]["mesh"]
        if (EXAMPLES / mesh).resolve().parent == EXAMPLES.resolve() and p.stem not in SLOW | NOT_REPEATABLE:
            names.append(p.stem)
    return names


def figures(result: dict) -> dict:
    """The recorded numbers of a result.json: its metric blocks, verification and baseline metrics."""
    out = {b: result[b] for b in BLOCKS if isinstance(result.get(b), dict)}
    if isinstance(result.get("verification"), dict):
        out["verification"] = result["verification"]["metrics"]
    if isinstance(result.get("baseline"), dict) and "compliance_ratio" in result["baseline"]:
        out["baseline"] = {"compliance_ratio": result["baseline"]["compliance_ratio"]}
    return out


def run_cli(name: str, verify: bool) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-c", "import sys; from stressform.cli import main; sys.exit(main())", "run",
               str(EXAMPLES / f"{name}.toml"), "-o", tmp, "--quiet"] + ([] if verify else ["--no-verify"])
        subprocess.run(cmd, check=True, env=os.environ | CNR_ENV)
        return figures(json.loads((Path(tmp) / "result.json").read_text()))


def main(names: list[str]) -> None:
    data = json.loads(OUT.read_text()) if OUT.is_file() else {}
    for name in names or small_examples():
        data[name] = run_cli(name, verify=False)
        if name in VERIFIED:
            data[name + "+verify"] = run_cli(name, verify=True)
        print(name, flush=True)
        OUT.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
