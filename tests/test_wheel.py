"""A non-editable install: the built wheel ships suites/, policies/ and results/reference/.

Builds the wheel from a copy of the working tree (offline: --no-build-isolation, the venv's
setuptools), installs it with --no-deps into a fresh venv whose only other path is the dependency
site-packages (a .pth line: the editable deva_bench finder there is not activated), and runs the
INSTALLED `deva-bench` from a temp cwd.
"""
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from conftest import REPO, deva_cmd

TREE = ("pyproject.toml", "setup.py", "MANIFEST.in", "README.md", "deva_bench", "suites", "policies",
        "results/reference")
IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "_data", "*.egg-info")


def _run(cmd, **kw):
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=180, **kw)
    assert p.returncode == 0, f"{cmd}: rc={p.returncode}\n{p.stdout[-2000:]}\n{p.stderr[-4000:]}"
    return p.stdout


def _clean_env() -> dict:
    env = {k: v for k, v in os.environ.items()
           if not k.startswith("DEVA_") and k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env["PYTHONNOUSERSITE"] = "1"
    return env


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"
    for name in TREE:
        s = REPO / name
        (src / name).parent.mkdir(parents=True, exist_ok=True)
        if s.is_dir():
            shutil.copytree(s, src / name, ignore=IGNORE)
        else:
            shutil.copy2(s, src / name)
    dist = base / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
          "-q", "-w", str(dist), str(src)], env=_clean_env())
    (wheel,) = dist.glob("deva_bench-*.whl")
    # the venv lies inside some unrelated git repository (as a .venv inside a checkout does)
    _run(["git", "init", "-q", str(base)])
    _run(["git", "-C", str(base), "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "--allow-empty",
          "-m", "unrelated"])
    venv = base / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)])
    py = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "--no-index", "-q",
          str(wheel)], env=_clean_env())
    site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).strip())
    (site / "_deva_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    cwd = base / "elsewhere"
    cwd.mkdir()
    return {"wheel": wheel, "venv": venv, "py": py, "site": site, "cwd": cwd}


def test_wheel_ships_the_data_folders(installed):
    import zipfile
    names = set(zipfile.ZipFile(installed["wheel"]).namelist())
    for rel in ("suites/libero.yaml", "suites/yam/lift_pot.yaml", "policies/zero.yaml",
                "reference/deva_paper.yaml"):
        assert f"deva_bench/_data/{rel}" in names, rel


def test_installed_copy_is_what_runs(installed):
    out = _run([str(installed["py"]), "-c",
                "import deva_bench, deva_bench.paths as p; print(deva_bench.__file__); "
                "print(p.suites_dir()); print(p.policies_dir()); print(p.reference_dir())"],
               cwd=installed["cwd"], env=_clean_env())
    lines = out.split()
    for line in lines:
        assert Path(line).resolve().is_relative_to(installed["venv"].resolve()), line
        assert not Path(line).resolve().is_relative_to(REPO.resolve()), line


@pytest.mark.parametrize("verb", ["suites", "policies"])
def test_installed_cli_lists_everything(installed, verb):
    exe = installed["venv"] / "bin" / "deva-bench"
    got = _run([str(exe), verb], cwd=installed["cwd"], env=_clean_env())
    want = _run([*deva_cmd(), verb], cwd=REPO, env=_clean_env())  # the source checkout's listing
    assert got == want
    assert ("libero_spatial" in got and "yam" in got) if verb == "suites" else ("yam_expert" in got and "zero" in got)


def test_installed_reference_numbers(installed):
    out = _run([str(installed["py"]), "-c",
                "from deva_bench.report.reference import available, load_references; "
                "print(available()); print(len(load_references('paper')))"],
               cwd=installed["cwd"], env=_clean_env())
    assert "deva_paper" in out.splitlines()[0]
    assert int(out.splitlines()[1]) > 0


def test_installed_copy_is_not_mistaken_for_a_checkout(installed):
    """An installed wheel records no git commit (its folder is site-packages, here inside an
    unrelated repository) but its version; another interpreter (--sim-python) is given a path
    holding only this deva_bench, never site-packages."""
    out = _run([str(installed["py"]), "-c",
                "import json, os; from deva_bench.store.manifest import git_commit; "
                "from deva_bench.paths import import_root; r = import_root(); "
                "print(json.dumps([git_commit(), str(r), sorted(os.listdir(r)), str((r / 'deva_bench').resolve())]))"],
               cwd=installed["cwd"], env=_clean_env())
    import json
    git, root, listing, target = json.loads(out)
    assert git["commit"] is None and git["installed"], git
    assert listing == ["deva_bench"] and Path(target) == installed["site"].resolve() / "deva_bench", (listing, target)
    assert not Path(root).resolve().is_relative_to(installed["site"].resolve())
