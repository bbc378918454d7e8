"""The documentation: the site builds with warnings as errors (internal links checked), the README
is short and self-contained, and every command the tutorials and how-to guides print runs as
printed (those marked "not run by the tests" excepted, and kept few)."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
SKIP = "# not run by the tests"  # the first line of a block the tests leave alone (installs, fails on purpose)
LONG = "# long: not run by the tests"  # the first line of a block that takes minutes
BLOCK = re.compile(r"^```(sh|python)\n(.*?)^```$", re.M | re.S)

sphinx = pytest.importorskip("sphinx", reason="the docs extra (pip install -e '.[docs]') builds the site")


def test_the_site_builds_with_warnings_as_errors(tmp_path):
    out = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                          "-d", str(tmp_path / "doctrees"), str(DOCS), str(tmp_path / "html")],
                         capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-4000:]
    html = (tmp_path / "html" / "reference" / "cli.html").read_text(encoding="utf-8")
    assert "fts-mj sweep" in html and "--vary" in html  # the CLI reference is the parser's
    keys = (tmp_path / "html" / "reference" / "keys.html").read_text(encoding="utf-8")
    assert "gains.k1" in keys and "links.loss_rate" in keys  # the keys page is the schema's
    run = (tmp_path / "html" / "results" / "paper-run.html").read_text(encoding="utf-8")
    assert "fts-result" in run  # quoted numbers are rendered from results/


def test_a_broken_internal_link_fails_the_build(tmp_path):
    """The site's own configuration (conf.py and its extensions) on a two-page site: it builds,
    and one link to a page that does not exist fails it. (A copy of the whole site took 100 s
    of the suite for the same fact.)"""
    import shutil

    docs = tmp_path / "docs"
    docs.mkdir()
    shutil.copy(DOCS / "conf.py", docs)
    shutil.copytree(DOCS / "_ext", docs / "_ext", ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "results").symlink_to(ROOT / "results")  # conf.py reads its spans from ../results
    (docs / "index.md").write_text("# Site\n\n```{toctree}\npage\n```\n", encoding="utf-8")
    (docs / "page.md").write_text("# Page\n\nSee [the site](index.md).\n", encoding="utf-8")

    def build():
        return subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-E", "-b", "html",
                               str(docs), str(tmp_path / "html")], capture_output=True, text=True, timeout=600,
                              cwd=ROOT)

    ok = build()
    assert ok.returncode == 0, ok.stderr[-2000:]
    (docs / "page.md").open("a", encoding="utf-8").write("\nSee [nowhere](no-such-page.md).\n")
    out = build()
    assert out.returncode != 0 and "no-such-page" in out.stderr, out.stderr[-2000:]


def test_the_readme_is_short_and_points_inside_the_repository():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 200
    assert not re.search(r"https?://|www\.", text)
    for target in re.findall(r"\]\(([^)#]+)", text):  # every relative link names a file of the repository
        assert (ROOT / target).exists(), target
    for line in ("python -m pip install -e . && fts-mj run --out runs/paper",
                 "python -m pip install -e '.[test]' && python -m pytest -q"):  # the two quick-start commands
        assert line in text


def _blocks():
    out = []
    for page in sorted([*(DOCS / "tutorials").glob("*.md"), *(DOCS / "howto").glob("*.md")]):
        for k, m in enumerate(BLOCK.finditer(page.read_text(encoding="utf-8"))):
            lang, body = m.groups()
            first = body.splitlines()[0] if body.strip() else ""
            # a page's blocks share one worker (pytest-xdist's loadgroup): a later block may read
            # what an earlier one wrote in that worker's folder
            marks = [pytest.mark.xdist_group(f"docs-{page.stem}")]
            if first.startswith((SKIP, LONG)):
                marks.append(pytest.mark.skip(reason=first.lstrip("# ")))
            out.append(pytest.param(page.relative_to(DOCS).as_posix(), lang, body, id=f"{page.stem}-{k}", marks=marks))
    return out


BLOCKS = _blocks()


def test_few_blocks_are_left_out():
    left = [b for b in BLOCKS if any(m.name == "skip" for m in b.marks)]
    assert len(left) <= 10 and len(left) < len(BLOCKS) / 3, [b.id for b in left]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """A fresh folder with the repository's examples/ and models/, as a user's clone has them;
    the blocks of a page run in order there, so a later block may use an earlier one's run."""
    d = tmp_path_factory.mktemp("docs-commands")
    for name in ("examples", "models", "scripts"):
        os.symlink(ROOT / name, d / name)
    return d


def _needs_gl(body: str) -> bool:
    return bool(re.search(r"fts-mj (video|snapshot)|make_paper_media", body))


@pytest.mark.parametrize("page, lang, body", BLOCKS)
def test_a_documented_command_runs_as_printed(workdir, page, lang, body):
    if _needs_gl(body):
        from fts_mj.media import glbackend

        if glbackend.problem:
            pytest.skip("no off-screen OpenGL library: the video commands need one")
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    bindir = str(Path(sys.executable).parent)  # the fts-mj of this environment
    env["PATH"] = bindir + os.pathsep + env.get("PATH", "")
    if lang == "python":
        cmd = [sys.executable, "-c", body]
    else:
        cmd = ["bash", "-euo", "pipefail", "-c", body]
    out = subprocess.run(cmd, cwd=workdir, env=env, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, f"{page}:\n{body}\nexit {out.returncode}\n{out.stderr[-3000:]}"
