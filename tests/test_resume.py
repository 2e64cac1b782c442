"""Resume everywhere or refuse (issue 21, item 3): thickness, reinforce and engrave checkpoint every
iteration and a resumed run ends with the uninterrupted run's design; a checkpoint of another
problem, or a damaged one, is refused with a note and the run starts over.

Reference: the uninterrupted run of the same problem in another process. Both run under MKL's
reproducible mode (MKL_CBWR=AUTO, MKL_DYNAMIC=FALSE, set before the process starts: PARDISO is then
bitwise repeatable), so the designs must agree to the bit; volume and compliance are asserted to
1e-9 relative and the design arrays by their sha256. Each run is a subprocess that a progress-free
hook kills with SIGKILL right after the k-th checkpoint is written (k inside the run).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import stressform
from stressform.methods import checkpoint as ckpt
from stressform.problem import load_problem

from conftest import thickness_plate_problem

EXAMPLES = Path(stressform.__file__).parent / "examples"
RTOL = 1e-9

#: The child: runs ``optimize`` of a method on a problem once per (checkpoint, mode, out) triple;
#: mode "fresh" (no checkpoint), "write", "resume" or "killK" (SIGKILL after the K-th save).
CHILD = r"""
import hashlib, json, os, signal, sys
from pathlib import Path
import numpy as np
from stressform.methods import checkpoint as ckpt
from stressform.problem import load_problem

method, toml, *runs = sys.argv[1:]
real, count = ckpt.save, [0]
mod = __import__(f"stressform.methods.{method}.pipeline", fromlist=["optimize"])
for ck, mode, out in zip(runs[::3], runs[1::3], runs[2::3]):
    if mode.startswith("kill"):
        def save(*a, k=int(mode[4:]), **kw):
            real(*a, **kw)
            count[0] += 1
            if count[0] == k:
                os.kill(os.getpid(), signal.SIGKILL)
        ckpt.save = save
    r = mod.optimize(load_problem(toml), checkpoint=None if ck == "-" else Path(ck), resume=mode == "resume")
    if method == "thickness":
        vol, comp, arrays = r.final.metrics["volume"], r.final.metrics["compliance"], [r.t_vertex]
    elif method == "reinforce":
        vol, comp = r.method["volume_blocks"], r.method["beam_model"]["compliance"]
        arrays = [r.cells.widths, r.cells.heights]
    else:
        vol, comp = r.final["volume"], r.final["compliance"]
        arrays = [np.asarray(r.design[k]) for k in sorted(r.design)]
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    np.savez(out + ".npz", *arrays)
    Path(out).write_text(json.dumps({"volume": vol, "compliance": comp, "hash": h.hexdigest(),
                                     "notes": r.notes, "iterations": r.method["iterations"]}))
"""


def _child(method: str, toml: Path, *runs) -> subprocess.CompletedProcess:
    src = str(Path(stressform.__file__).resolve().parents[1])
    env = dict(os.environ, MKL_CBWR="AUTO", MKL_DYNAMIC="FALSE",
               PYTHONPATH=os.pathsep.join([src] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    args = [str(a) for run in runs for a in run]
    return subprocess.run([sys.executable, "-c", CHILD, method, str(toml), *args], env=env,
                          capture_output=True, text=True, timeout=600)


def _result(out: Path) -> dict:
    res = json.loads(out.read_text())
    with np.load(str(out) + ".npz") as data:
        res["arrays"] = [data[k] for k in sorted(data.files, key=lambda k: int(k.split("_")[1]))]
    return res


def _thickness_problem(folder: Path, extra: str = "") -> Path:
    # the cantilever plate of test_thickness, three patches and an MMA phase 2 (direct_limit below
    # its 35 transitional vertices): patch LP, joint MMA, then both again with the MMA's asymptotes
    # and move limits kept from the first cycle; 13 iterations, converged
    return thickness_plate_problem(folder, 20e6, "patches = 3\ndirect_limit = 10\n" + extra)


def _example(folder: Path, name: str, replace: dict | None = None) -> Path:
    """A shipped example in ``folder``, its mesh by absolute path, its [check] table dropped."""
    text = (EXAMPLES / f"{name}.toml").read_text().split("\n[check]")[0]
    for line in text.splitlines():
        if line.startswith("mesh = "):
            mesh = line.split("=", 1)[1].strip().strip('"')
            text = text.replace(line, f'mesh = "{(EXAMPLES / mesh).as_posix()}"')
    for old, new in (replace or {}).items():
        assert old in text
        text = text.replace(old, new)
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


#: method -> (problem writer, k: the checkpoint after which the first run is killed)
CASES = {
    # 13 SLP/MMA iterations; killed inside the first MMA phase
    "thickness": (_thickness_problem, 6),
    # the shipped small shelf: 25 local-global iterations (converged), then post-processing and repair
    "reinforce": (lambda folder: _example(folder, "shelf-small"), 10),
    # the shipped cantilever plate, 5 of its 21 GCMMA iterations (max_iterations = 5)
    "engrave": (lambda folder: _example(folder, "engrave-plate", {"max_iterations = 120": "max_iterations = 5"}), 3),
}


@pytest.fixture(scope="module", params=sorted(CASES))
def runs(request, tmp_path_factory):
    """Per method: a run killed after checkpoint k, its resumption, and (in a third process) the
    uninterrupted run and resumptions from a foreign and from a truncated checkpoint."""
    method = request.param
    folder = tmp_path_factory.mktemp(method)
    make, k = CASES[method]
    toml = make(folder)
    ck = folder / "ck.npz"
    out = {"method": method, "toml": toml, "k": k, "checkpoint": ck}
    killed = _child(method, toml, (ck, f"kill{k}", folder / "killed.json"))
    out["killed_returncode"] = killed.returncode
    out["saved"], note = ckpt.load(ck, ckpt.fingerprint(load_problem(toml)))
    assert note is None, note
    # another problem's checkpoint (the same state under a tweaked material's fingerprint) and the
    # checkpoint cut in the middle
    other = folder / "other.toml"
    other.write_text(toml.read_text().replace("[material]", "[material]\ndensity = 1300.0"))
    ckpt.save(folder / "foreign.npz", out["saved"], ckpt.fingerprint(load_problem(other)))
    data = ck.read_bytes()
    (folder / "truncated.npz").write_bytes(data[:len(data) // 2])
    resumed = _child(method, toml, (ck, "resume", folder / "resumed.json"))
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    # the uninterrupted run, in another process than the resumed one
    others = _child(method, toml, ("-", "fresh", folder / "fresh.json"),
                    (folder / "foreign.npz", "resume", folder / "foreign.json"),
                    (folder / "truncated.npz", "resume", folder / "truncated.json"))
    assert others.returncode == 0, others.stderr[-3000:]
    for name in ("fresh", "resumed", "foreign", "truncated"):
        out[name] = _result(folder / f"{name}.json")
    return out


def _assert_same_design(res: dict, ref: dict) -> None:
    for key in ("volume", "compliance"):
        rel = abs(res[key] - ref[key]) / abs(ref[key])
        assert rel <= RTOL, f"{key}: {res[key]!r} against {ref[key]!r} ({rel:.3g} relative)"
    diff = max(float(np.max(np.abs(a - b), initial=0.0)) for a, b in zip(res["arrays"], ref["arrays"]))
    assert res["hash"] == ref["hash"], f"the designs differ (largest difference {diff:.3g})"
    assert res["iterations"] == ref["iterations"]


def test_killed_run_resumes_to_the_uninterrupted_design(runs):
    k = runs["k"]
    assert runs["killed_returncode"] == -signal.SIGKILL
    assert runs["fresh"]["iterations"] > k, "the kill must fall strictly inside the run"
    assert runs["saved"]["iteration"] == k
    assert "resumed from checkpoint ck.npz" in " ".join(runs["resumed"]["notes"])
    _assert_same_design(runs["resumed"], runs["fresh"])


def test_checkpoint_of_another_problem_is_refused(runs):
    assert "checkpoint foreign.npz was written for another problem/mesh; started over" in runs["foreign"]["notes"]
    _assert_same_design(runs["foreign"], runs["fresh"])


def test_truncated_checkpoint_is_refused(runs):
    notes = [n for n in runs["truncated"]["notes"] if n.startswith("checkpoint truncated.npz unreadable (")]
    assert notes and notes[0].endswith("); started over")
    _assert_same_design(runs["truncated"], runs["fresh"])


def test_missing_checkpoint_starts_from_the_beginning(tmp_path):
    from stressform.methods.thickness.pipeline import optimize

    path = _thickness_problem(tmp_path, "max_iterations = 1")
    res = optimize(load_problem(path), checkpoint=tmp_path / "none.npz", resume=True)
    assert "no checkpoint none.npz to resume from; started from the beginning" in res.notes
    assert (tmp_path / "none.npz").is_file()           # written after the iteration, left for the caller


# ------------------------------------------------------------------------------------------------
# the checkpoint file itself


def test_state_round_trips_exactly(tmp_path):
    rng = np.random.default_rng(3)
    state = {"x": rng.random(7), "n": np.arange(5, dtype=np.int64), "flag": True, "none": None,
             "third": 1.0 / 3.0, "tiny": 5e-324, "inf": float("inf"), "nan": float("nan"), "big": 2**70,
             "nested": {"mma": {"low": rng.random(3), "prev": [rng.random(3), rng.random(3)]}, "empty": []},
             "pair": (np.float64(0.1), "a"), "history": [{"histogram": np.arange(10), "volume": 0.1 + 0.2}]}
    ckpt.save(tmp_path / "s.npz", state, "abc")
    back, note = ckpt.load(tmp_path / "s.npz", "abc", required=("x", "history"))
    assert note is None
    assert np.array_equal(back["x"], state["x"]) and back["x"].dtype == np.float64
    assert back["n"].dtype == np.int64 and np.array_equal(back["n"], state["n"])
    assert back["third"] == 1.0 / 3.0 and back["tiny"] == 5e-324 and back["inf"] == float("inf")
    assert np.isnan(back["nan"]) and back["big"] == 2**70 and back["flag"] is True and back["none"] is None
    assert np.array_equal(back["nested"]["mma"]["prev"][1], state["nested"]["mma"]["prev"][1])
    assert back["nested"]["empty"] == [] and back["pair"] == (0.1, "a")
    assert back["history"][0]["volume"] == 0.1 + 0.2
    assert np.array_equal(back["history"][0]["histogram"], np.arange(10))
    # another fingerprint, a missing key, and no file
    assert ckpt.load(tmp_path / "s.npz", "xyz") == (None, "checkpoint s.npz was written for another problem/mesh; "
                                                          "started over")
    none, note = ckpt.load(tmp_path / "s.npz", "abc", required=("alpha",))
    assert none is None and note.startswith("checkpoint s.npz unreadable (") and "alpha" in note
    assert ckpt.load(tmp_path / "t.npz", "abc")[1] == "no checkpoint t.npz to resume from; started from the beginning"
    with pytest.raises(TypeError, match="x.0"):
        ckpt.save(tmp_path / "u.npz", {"x": [object()]}, "abc")


def test_damaged_checkpoints_are_unreadable(tmp_path):
    ckpt.save(tmp_path / "s.npz", {"x": np.linspace(0, 1, 1000)}, "abc")
    data = (tmp_path / "s.npz").read_bytes()
    flipped = bytearray(data)
    flipped[len(data) // 3] ^= 0xFF                     # inside the array's bytes: a CRC error
    for name, content in (("cut.npz", data[:-40]), ("flip.npz", bytes(flipped)), ("empty.npz", b""),
                          ("text.npz", b"not a checkpoint")):
        (tmp_path / name).write_bytes(content)
        state, note = ckpt.load(tmp_path / name, "abc")
        assert state is None and note.startswith(f"checkpoint {name} unreadable (") and note.endswith("); started over")
    np.savez(tmp_path / "plain.npz", x=np.zeros(3))     # an npz, but no checkpoint
    assert "unreadable" in ckpt.load(tmp_path / "plain.npz", "abc")[1]


def test_fingerprint_follows_physics_options_and_mesh_not_max_iterations(tmp_path):
    path = _thickness_problem(tmp_path)
    base = ckpt.fingerprint(load_problem(path))
    text = path.read_text()
    assert ckpt.fingerprint(load_problem(path)) == base
    for old, new in (("max_stress = 20e6", "max_stress = 20e6\nmax_iterations = 3"),):
        path.write_text(text.replace(old, new))
        assert ckpt.fingerprint(load_problem(path)) == base
    for old, new in (("patches = 3", "patches = 4"), ("-5.0", "-5.5"), ('preset = "ABS"', 'preset = "PLA"'),
                     ("thickness = 2.0", "thickness = 2.5"), ('fix = "all"', 'fix = "pin"')):
        path.write_text(text.replace(old, new))
        assert ckpt.fingerprint(load_problem(path)) != base, (old, new)
    path.write_text(text)
    mesh = tmp_path / "plate.obj"
    mesh.write_text(mesh.read_text().replace("v 0 0 0", "v 0 0 1e-9", 1))
    assert ckpt.fingerprint(load_problem(path)) != base


#: A ``stressform run`` killed after its k-th checkpoint (the CLI in-process, ckpt.save patched).
KILLED_CLI = r"""
import os, signal, sys
from stressform.methods import checkpoint as ckpt
from stressform.cli import main
real, count, k = ckpt.save, [0], int(sys.argv[1])
def save(*a, **kw):
    real(*a, **kw)
    count[0] += 1
    if count[0] == k:
        os.kill(os.getpid(), signal.SIGKILL)
ckpt.save = save
sys.exit(main(sys.argv[2:]))
"""


def test_run_resume_through_the_command_line_ends_with_the_uninterrupted_result(tmp_path):
    """``stressform run --resume`` (the workflow's path): the checkpoint lives in the output folder,
    the resumed run's result.json figures equal an uninterrupted run's to 1e-9 (CNR mode), it notes
    the resumption, and the checkpoint is removed once the outputs are written."""
    toml = _example(tmp_path, "shelf-small")
    env = dict(os.environ, MKL_CBWR="AUTO", MKL_DYNAMIC="FALSE")
    run = ["run", str(toml), "--quiet", "--no-verify", "-o"]
    killed = subprocess.run([sys.executable, "-c", KILLED_CLI, "10", *run, str(tmp_path / "a")], env=env,
                            capture_output=True, text=True, timeout=600)
    assert killed.returncode == -signal.SIGKILL
    assert (tmp_path / "a" / "reinforce-checkpoint.npz").is_file()
    for args in ([*run, str(tmp_path / "a"), "--resume"], [*run, str(tmp_path / "b")]):
        proc = subprocess.run([sys.executable, "-m", "stressform", *args], env=env, capture_output=True, text=True,
                              timeout=600)
        assert proc.returncode == 0, proc.stderr[-2000:]
    resumed, fresh = (json.loads((tmp_path / d / "result.json").read_text()) for d in ("a", "b"))
    assert not (tmp_path / "a" / "reinforce-checkpoint.npz").exists()
    assert any("resumed from checkpoint reinforce-checkpoint.npz" in n for n in resumed["notes"])
    for block in ("metrics", "final"):
        for key, ref in fresh[block].items():
            if isinstance(ref, float):
                assert resumed[block][key] == pytest.approx(ref, rel=RTOL, abs=0.0), (block, key)
    assert resumed["method"]["iterations"] == fresh["method"]["iterations"]
