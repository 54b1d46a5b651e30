"""Build hook: the wheel ships the checkout's example specs (specs/*.yaml, their one source)
as package data under chainsym/examples/, so that an installed chainsym finds them by name
(chainsym examples, chainsym check paper-unicycle). Everything else is in pyproject.toml."""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

SPECS = Path(__file__).resolve().parent / "specs"


class BuildPyWithSpecs(build_py):
    """build_py, then specs/*.yaml copied to <build>/chainsym/examples/."""

    def run(self):
        super().run()
        specs = sorted(SPECS.glob("*.yaml"))
        if not specs:
            raise SystemExit(f"chainsym build: no specs in {SPECS}: the wheel would ship none")
        out = Path(self.build_lib) / "chainsym" / "examples"
        self.mkpath(str(out))
        for spec in specs:
            self.copy_file(str(spec), str(out / spec.name))


setup(cmdclass={"build_py": BuildPyWithSpecs})
