"""Build hook: ship the repository's top-level data folders inside the wheel.

``suites/``, ``policies/`` and ``results/reference/`` stay top-level in the repository (where
people edit them); a built wheel carries copies as ``deva_bench/_data/{suites,policies,reference}``,
which :mod:`deva_bench.paths` finds when there is no source checkout around the package.
Everything else is declared in pyproject.toml.
"""
import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
# repository folder -> name under deva_bench/_data (keep in sync with deva_bench/paths.py)
DATA = {"suites": "suites", "policies": "policies", "results/reference": "reference"}


class BuildPyWithData(build_py):
    """build_py that also copies the data folders into the built package (not for editable installs)."""

    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return  # an editable install reads the repository's folders directly
        for src, name in DATA.items():
            dest = Path(self.build_lib) / "deva_bench" / "_data" / name
            shutil.rmtree(dest, ignore_errors=True)
            shutil.copytree(ROOT / src, dest, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))


setup(cmdclass={"build_py": BuildPyWithData})
