"""The one writer (fts_mj/atomic.py) loses nothing (issue 20, items 1-5): it never replaces a
link, a FIFO, a device node or a folder, nor (with the run folder) a file of a set it is not
writing; a video added to a run keeps the manifest true; JSON gets null, named, for NaN."""
import hashlib
import json
import math
import os
import stat
from pathlib import Path

import numpy as np
import pytest

from fts_mj.atomic import NON_FINITE, atomic_path, json_safe, move_in, open_lock, write_json, write_text
from fts_mj.cli import main
from fts_mj.errors import OutputError
from fts_mj.runfolder import LOCK, MANIFEST, FolderLock, folder_state

SHORT = ["--no-video", "--no-figures", "--set", "sim.t_final=0.2", "--set", "schedule.clip_to_run=true"]
TINY_VIDEO = ["--width", "64", "--height", "48", "--fps", "10"]


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def manifest_true(folder: Path) -> dict:
    """The manifest's files, after checking that each is there with its bytes and SHA-256."""
    files = json.loads((folder / MANIFEST).read_text())["files"]
    for name, f in files.items():
        data = (folder / name).read_bytes()
        assert len(data) == f["bytes"] and hashlib.sha256(data).hexdigest() == f["sha256"], name
    return files


def specials(tmp_path: Path) -> dict:
    """A symbolic link (to a file whose bytes must survive), a FIFO, a folder; a device node when
    this process may make one (root): name -> (path, test that it is still what it was)."""
    (tmp_path / "target.txt").write_text("precious\n")
    made = {"link": tmp_path / "link.out", "fifo": tmp_path / "fifo.out", "folder": tmp_path / "folder.out"}
    made["link"].symlink_to(tmp_path / "target.txt")
    os.mkfifo(made["fifo"])
    made["folder"].mkdir()
    tests = {"link": os.path.islink, "fifo": lambda p: stat.S_ISFIFO(os.lstat(p).st_mode), "folder": os.path.isdir}
    try:
        os.mknod(tmp_path / "null.out", 0o666 | stat.S_IFCHR, os.makedev(1, 3))
        made["device"] = tmp_path / "null.out"
        tests["device"] = lambda p: stat.S_ISCHR(os.lstat(p).st_mode)
    except PermissionError:
        pass
    return {k: (p, tests[k]) for k, p in made.items()}


# ---- the writer itself ---------------------------------------------------------------------------
def test_the_writer_replaces_a_regular_file_and_refuses_links_fifos_devices_folders(tmp_path):
    plain = tmp_path / "plain.out"
    plain.write_text("old")
    write_text(plain, "new")
    assert plain.read_text() == "new"
    for kind, (path, still) in specials(tmp_path).items():
        for write in (lambda p: write_text(p, "x"), lambda p: write_json(p, {"a": 1})):
            with pytest.raises(OutputError, match=kind if kind != "device" else "character device") as err:
                write(path)
            assert str(path) in str(err.value) and "\n" not in str(err.value)
            assert still(path), kind
        src = tmp_path / "src.part"
        src.write_text("complete")
        with pytest.raises(OutputError):
            move_in(src, path)
        assert still(path) and src.exists()
    assert (tmp_path / "target.txt").read_text() == "precious\n"  # never written through the link
    assert not list(tmp_path.glob(".*.part"))  # nothing half-written left behind


def test_a_link_put_in_place_while_writing_is_not_replaced(tmp_path):
    path = tmp_path / "out.txt"
    (tmp_path / "target.txt").write_text("precious")
    with pytest.raises(OutputError, match="symbolic link"):
        with atomic_path(path) as tmp:
            tmp.write_text("new")
            path.symlink_to(tmp_path / "target.txt")
    assert path.is_symlink() and (tmp_path / "target.txt").read_text() == "precious"


def test_a_symlinked_lock_file_is_refused_and_its_target_not_truncated(tmp_path):
    (tmp_path / "keep.txt").write_text("precious\n")
    run = tmp_path / "run"
    run.mkdir()
    (run / LOCK).symlink_to(tmp_path / "keep.txt")
    with pytest.raises(OutputError, match="symbolic link"):
        FolderLock(run).acquire()
    assert (tmp_path / "keep.txt").read_text() == "precious\n" and (run / LOCK).is_symlink()
    os.mkfifo(tmp_path / "fifo")
    with pytest.raises(OutputError, match="FIFO"):
        open_lock(tmp_path / "fifo")
    fd = open_lock(tmp_path / "fresh.lock")  # a plain lock file: created, usable
    os.close(fd)
    assert (tmp_path / "fresh.lock").is_file()


def test_json_nulls_a_non_finite_number_and_names_it(tmp_path):
    obj = {"a": 1.5, "b": math.nan, "c": [1.0, math.inf, np.float64(-np.inf)], "d": {"e": np.array([np.nan, 2.0])},
           "ok": np.float64(3.0), "n": None}
    clean = json_safe(obj)
    assert clean["b"] is None and clean["c"] == [1.0, None, None] and clean["d"]["e"] == [None, 2.0]
    assert clean["ok"] == 3.0 and clean["n"] is None
    assert clean[NON_FINITE] == {"b": "nan", "c[1]": "inf", "c[2]": "-inf", "d.e[0]": "nan"}
    assert math.isnan(obj["b"])  # the caller's object is not changed
    write_json(tmp_path / "m.json", obj)
    assert json.loads((tmp_path / "m.json").read_text()) == clean
    assert NON_FINITE not in json_safe({"a": 1.0, "b": [2, 3]})  # no key when every value is finite


# ---- item 5: a non-finite torque on the first tick ----------------------------------------------
@pytest.mark.parametrize("override", ["gains.k1=1e308", "leader.velocity=[1e308,1e308]"])
def test_a_non_finite_first_tick_keeps_the_partial_run_with_named_nulls(tmp_path, capsys, override):
    out = tmp_path / "run"
    assert main(["run", "--out", str(out), *SHORT, "--set", override]) == 2
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if "error:" in ln]
    assert len(err) == 1 and "diverged at t = 0.0000 s" in err[0], err
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] is False and "diverged" in m["error"]
    assert m[NON_FINITE] and set(m[NON_FINITE].values()) <= {"nan", "inf", "-inf"}
    for path in m[NON_FINITE]:  # each named value is a null in the file
        v = m
        for part in path.replace("]", "").replace("[", ".").split("."):
            v = v[int(part)] if isinstance(v, list) else v[part]
        assert v is None, path
    assert {"trajectory.npz", "metrics.json", "scenario.toml"} <= set(manifest_true(out))
    assert len(np.load(out / "trajectory.npz")["t"]) >= 1


# ---- item 2: a user's own files --------------------------------------------------------------------
def test_a_users_own_run_named_files_are_not_deleted(tmp_path, capsys, monkeypatch):
    u = tmp_path / "u"
    u.mkdir()
    for name in ("sync.mp4", "trajectory.csv"):
        (u / name).write_text("mine\n")
    for extra in ([], ["--force"]):
        assert main(["run", "--out", str(u), *SHORT, "--csv", *extra]) == 2
        line = one_line(capsys.readouterr().err)
        assert "sync.mp4" in line and "trajectory.csv" in line and "did not write" in line
        assert all((u / n).read_text() == "mine\n" for n in ("sync.mp4", "trajectory.csv"))
    monkeypatch.chdir(u)  # --out . : the same
    assert main(["run", "--out", ".", *SHORT]) == 2
    assert (u / "sync.mp4").read_text() == "mine\n" and not (u / "metrics.json").exists()


def test_a_users_file_beside_a_complete_run_is_not_replaced_by_the_next(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--out", str(out), *SHORT]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file() and p.name != LOCK}
    (out / "trajectory.csv").write_text("mine\n")  # not in the run's manifest
    assert main(["run", "--out", str(out), *SHORT, "--csv"]) == 2
    assert "trajectory.csv" in one_line(capsys.readouterr().err)
    assert (out / "trajectory.csv").read_text() == "mine\n"
    assert {n: (out / n).read_bytes() for n in before} == before and folder_state(out)[0] == "complete"
    assert main(["run", "--out", str(out), *SHORT]) == 0  # a run that does not write it: the file stays
    assert (out / "trajectory.csv").read_text() == "mine\n" and "trajectory.csv" not in manifest_true(out)


def test_a_run_file_replaced_by_a_link_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--out", str(out), *SHORT]) == 0
    os.replace(out / "metrics.json", tmp_path / "m.json")
    (out / "metrics.json").symlink_to(tmp_path / "m.json")
    before = (tmp_path / "m.json").read_bytes()
    assert main(["run", "--out", str(out), *SHORT]) == 2
    assert "symbolic link" in one_line(capsys.readouterr().err)
    assert (out / "metrics.json").is_symlink() and (tmp_path / "m.json").read_bytes() == before


# ---- item 3: export-model --------------------------------------------------------------------------
def test_export_model_refuses_links_fifos_and_devices(tmp_path, capsys):
    for kind, (path, still) in specials(tmp_path).items():
        assert main(["export-model", "--out", str(path)]) == 2, kind
        assert str(path) in one_line(capsys.readouterr().err)
        assert still(path), kind
    assert (tmp_path / "target.txt").read_text() == "precious\n"
    assert main(["export-model", "--out", str(tmp_path / "scene.xml")]) == 0
    assert (tmp_path / "scene.xml").read_text().startswith("<mujoco")


def test_export_model_with_meshes_goes_through_the_writer(tmp_path, capsys):
    """The Jaco's meshes and XML: every file checked before the first is written."""
    out = tmp_path / "o"
    out.mkdir()
    (tmp_path / "target.xml").write_text("precious\n")
    (out / "scene.xml").symlink_to(tmp_path / "target.xml")
    assert main(["export-model", "--config", "jaco", "--out", str(out / "scene.xml")]) == 2
    assert "symbolic link" in one_line(capsys.readouterr().err)
    assert (tmp_path / "target.xml").read_text() == "precious\n" and sorted(os.listdir(out)) == ["scene.xml"]
    assert main(["export-model", "--config", "jaco", "--out", str(out / "jaco.xml")]) == 0
    assert (out / "jaco.xml").is_file() and len(os.listdir(out)) > 2


# ---- item 1: a video into a run folder -------------------------------------------------------------
def test_a_second_video_into_a_run_folder_keeps_its_manifest_true(tmp_path, capsys):
    r = tmp_path / "r"
    assert main(["run", "--out", str(r), *SHORT]) == 0
    run_files = manifest_true(r)
    assert main(["video", "--from", str(r), "--out", str(r / "sync.mp4"), *TINY_VIDEO]) == 0
    first = (r / "sync.mp4").read_bytes()
    assert main(["video", "--from", str(r), "--out", str(r / "sync.mp4"), *TINY_VIDEO, "--speed", "0.5"]) == 0
    assert (r / "sync.mp4").read_bytes() != first  # replaced by the slow-motion one
    files = manifest_true(r)
    assert set(files) == set(run_files) | {"sync.mp4"}
    assert all(files[n] == run_files[n] for n in run_files)  # the run's own files untouched
    assert folder_state(r)[0] == "complete"
    capsys.readouterr()
    assert main(["run", "--out", str(r), *SHORT]) == 0  # the folder is not refused afterwards


def test_a_video_of_another_scenario_never_makes_a_mixed_set(tmp_path, capsys):
    r = tmp_path / "r"
    assert main(["run", "--out", str(r), *SHORT]) == 0
    before = {p.name: p.read_bytes() for p in r.iterdir() if p.is_file() and p.name != LOCK}
    other = ["--set", "sim.t_final=0.3"]
    assert main(["video", "--out", str(r / "sync.mp4"), *TINY_VIDEO, *other]) == 2
    assert "different run" in one_line(capsys.readouterr().err)
    assert {n: (r / n).read_bytes() for n in before} == before and not (r / "sync.mp4").exists()
    assert main(["video", "--out", str(r / "sync.mp4"), *TINY_VIDEO, *other, "--force"]) == 0
    files = manifest_true(r)
    assert sorted(files) == ["scenario.toml", "sync.mp4"]  # the old run's files went with its scenario
    assert "t_final = 0.3" in (r / "scenario.toml").read_text()
    assert not (r / "trajectory.npz").exists() and not (r / "metrics.json").exists()


# ---- every write of the package goes through the writer ----------------------------------------
PACKAGE = Path(__file__).resolve().parent.parent / "fts_mj"
WRITING_CALLS = {"write_text", "write_bytes", "savez", "savez_compressed", "save", "savefig", "imwrite",
                 "write_frames", "replace", "rename", "move", "copy", "copyfile", "copy2", "tofile",
                 "export_with_assets", "fdopen", "mkstemp"}
# the writer itself; run folders moving the old set aside (never over a file) and the manifest;
# Pinocchio's private temporary file (mkstemp: created exclusively, it replaces nothing); the npz
# writer, which opens members of the archive in the file its one caller (Trajectory.save) opened
# inside ``with atomic_path(...)``
ALLOWED = {("atomic.py", None), ("runfolder.py", "publish"), ("model/oracle.py", "load_pinocchio"),
           ("trajectory.py", "write_npz")}


def _writes_outside_the_writer(path: Path) -> list[str]:
    import ast

    tree = ast.parse(path.read_text())
    rel = path.relative_to(PACKAGE).as_posix()
    found = []

    def visit(node, func, inside):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            func = node.name
        if isinstance(node, ast.With):  # ``with atomic_path(p) as tmp:``: the block writes tmp
            inside = inside or any(isinstance(i.context_expr, ast.Call) and getattr(i.context_expr.func, "id", getattr(
                i.context_expr.func, "attr", None)) == "atomic_path" for i in node.items)
        if isinstance(node, ast.Call) and not inside and (rel, None) not in ALLOWED and (rel, func) not in ALLOWED:
            name = getattr(node.func, "attr", getattr(node.func, "id", None))
            mode = [a.value for a in node.args[1:2] + [k.value for k in node.keywords if k.arg == "mode"]
                    if isinstance(a, ast.Constant) and isinstance(a.value, str)]
            is_module_fn = isinstance(node.func, ast.Attribute) and getattr(node.func.value, "id", "") in (
                "os", "shutil", "np", "numpy", "mjcf", "imageio_ffmpeg", "iio", "tempfile")
            if (name == "open" and any(c in m for m in mode for c in "wax+")) or (
                    name in WRITING_CALLS and (is_module_fn or name in ("write_text", "write_bytes", "savefig", "tofile"))
                    and not (isinstance(node.func, ast.Name))):
                found.append(f"{rel}:{node.lineno} {name}() in {func or 'module'}")
        for child in ast.iter_child_nodes(node):
            visit(child, func, inside)

    visit(tree, None, False)
    return found


def test_every_file_write_of_the_package_goes_through_the_writer():
    """No module opens a file for writing, saves, renames or copies one except inside
    ``with atomic_path(...)`` (the writer checks the target) or in the writer itself."""
    found = [w for p in sorted(PACKAGE.rglob("*.py")) for w in _writes_outside_the_writer(p)]
    assert not found, "writes that bypass fts_mj/atomic.py:\n" + "\n".join(found)
