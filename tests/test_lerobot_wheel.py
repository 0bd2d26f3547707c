"""An installed wheel starts LeRobot processes (``--policy lerobot``'s server, ``record --format
lerobot``'s writer) with this deva-bench only: PYTHONPATH and the working folder are the import root
(a folder holding just the package), never the wheel's site-packages, whose numpy/torch would
shadow the LeRobot venv's own."""
import json
from pathlib import Path

from test_wheel import _clean_env, _run, installed  # noqa: F401 (installed: the module's wheel fixture)

CHILD = ("import json, os, sys, deva_bench; "
         "print(json.dumps([os.getcwd(), os.environ['PYTHONPATH'].split(os.pathsep)[0], deva_bench.__file__]))")
PARENT = ("import subprocess, sys; from deva_bench.policy.lerobot.venv import process_options; "
          f"p = subprocess.run([sys.executable, '-c', {CHILD!r}], capture_output=True, text=True, check=True, "
          "**process_options()); print(p.stdout.strip())")


def test_installed_lerobot_processes_see_only_this_deva_bench(installed):  # noqa: F811
    out = _run([str(installed["py"]), "-c", PARENT], cwd=installed["cwd"], env=_clean_env())
    cwd, first, module = json.loads(out.strip().splitlines()[-1])
    site = installed["site"].resolve()
    for folder in (cwd, first):
        assert sorted(p.name for p in Path(folder).iterdir()) == ["deva_bench"], folder
        assert not Path(folder).resolve().is_relative_to(site), folder
    assert Path(module).resolve().is_relative_to(site / "deva_bench")
